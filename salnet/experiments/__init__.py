"""Experiments of Boularias, Kroemer & Peters (2012): the gridworld of section 4.1 / Fig. 2.

Library side of ``train.py`` / ``evaluate.py``: plain typed functions, no Hydra (the config
schemas in :mod:`salnet.experiments.schema` are plain dataclasses).
"""

from salnet.experiments.checkpoint import load_checkpoint, read_checkpoint, save_checkpoint
from salnet.experiments.gridworld import (
    GridworldEvaluation,
    evaluate_gridworld,
    model_from_weights,
    noise_curve_figure,
    train_gridworld,
)

__all__ = [
    "GridworldEvaluation",
    "evaluate_gridworld",
    "load_checkpoint",
    "model_from_weights",
    "noise_curve_figure",
    "read_checkpoint",
    "save_checkpoint",
    "train_gridworld",
]
