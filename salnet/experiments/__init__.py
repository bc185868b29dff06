"""Experiments of Boularias, Kroemer & Peters (2012) behind ``train.py`` / ``evaluate.py``.

One interface for every environment (:mod:`salnet.experiments.registry`): the gridworld of
section 4.1 / Fig. 2 (:mod:`salnet.experiments.gridworld`) and the grasping experiment of section
4.2 / Fig. 4 (:mod:`salnet.experiments.grasp`) are plug-ins; :mod:`salnet.experiments.runner`
runs any of them from typed configs (:mod:`salnet.experiments.schema`; no Hydra in the library),
:mod:`salnet.experiments.checkpoint` is the one checkpoint format and
:mod:`salnet.experiments.runs` keeps run folders atomic and resumable.
"""

from salnet.experiments.checkpoint import load_checkpoint, read_checkpoint, save_checkpoint
from salnet.experiments.gridworld import (
    GridworldEvaluation,
    evaluate_gridworld,
    model_from_weights,
    noise_curve_figure,
    noise_draw,
    score_on_draw,
    train_gridworld,
)
from salnet.experiments.registry import ENVS, ExperimentEnv, get_env, register_env

__all__ = [
    "ENVS",
    "ExperimentEnv",
    "GridworldEvaluation",
    "evaluate_gridworld",
    "get_env",
    "load_checkpoint",
    "model_from_weights",
    "noise_curve_figure",
    "noise_draw",
    "read_checkpoint",
    "register_env",
    "save_checkpoint",
    "score_on_draw",
    "train_gridworld",
]
