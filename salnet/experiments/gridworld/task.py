"""The gridworld task of one run, built once (paper sec. 4.1, Fig. 2(a)): the training map, the
training MDP and the value-iteration expert on it.

:class:`GridworldTask` is what training (:func:`~salnet.experiments.gridworld.train_gridworld`),
the training-map policy (:func:`~salnet.experiments.gridworld.training_policy`) and
``planner=robust`` (noised copies of the training MDP) share: the map is loaded, the MDP built
and the expert solved once per run.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import cast

import numpy as np

from salnet.envs import gridworld as gw
from salnet.experiments.gridworld.config import GridworldConfig, Start, mu0_scale_value
from salnet.model.demonstrations import Demonstration
from salnet.model.mdp import StructuredMDP

__all__ = ["GridworldTask", "check_map", "map_label", "resolve_map"]


def resolve_map(map_ref: str | Path) -> gw.GridLayout:
    """A shipped map by name (``train``, ``test1``, ``test2``) or an ASCII map file by path.

    Raises:
        FileNotFoundError: for a path that does not exist (and is no shipped name).
        ValueError: for a malformed map.
    """
    ref = str(map_ref)
    if ref in gw.SHIPPED_MAPS:
        return gw.load_shipped_map(ref)
    return gw.load_map(ref)


def check_map(key: str, map_ref: str | Path) -> gw.GridLayout:
    """:func:`resolve_map` for a config value: any failure is a ``ValueError`` naming ``key``
    (an unknown name lists the shipped maps; a malformed file keeps the loader's line/column)."""
    try:
        return resolve_map(map_ref)
    except FileNotFoundError:
        raise ValueError(
            f"{key}: {str(map_ref)!r} is neither a shipped map "
            f"{sorted(gw.SHIPPED_MAPS)} nor an existing map file"
        ) from None
    except ValueError as exc:
        raise ValueError(f"{key}: {exc}") from None


def map_label(map_ref: str | Path) -> str:
    """The label of a map in records and file names: a shipped name, or a file's stem."""
    ref = str(map_ref)
    return ref if ref in gw.SHIPPED_MAPS else Path(ref).stem


@dataclass(frozen=True)
class GridworldTask:
    """The training side of the gridworld experiment, built once per run.

    Attributes:
        train_map: the map reference (shipped name or path).
        layout: the training map (paper Fig. 2(a)).
        mdp: the training MDP (``learning_discount``, ``slip``, ``mu0_scale``,
            ``learning_start``, ``learning_horizon``).
        expert: (S,) the value-iteration optimal policy under ``R = phi1 - 20 phi2`` (the
            expert of sec. 4.1: the whole policy is demonstrated).
        slip: the dynamics' slip probability (of :attr:`plan_mdp` too).
    """

    train_map: str
    layout: gw.GridLayout
    mdp: StructuredMDP
    expert: np.ndarray
    slip: float

    @classmethod
    def build(
        cls,
        *,
        train_map: str | Path = "train",
        slip: float = 0.05,
        expert_discount: float = 0.95,
        true_weights: Sequence[float] = gw.TRUE_WEIGHTS,
        learning_discount: float = 0.95,
        learning_horizon: int | None = None,
        mu0_scale: str | float = "states",
        learning_start: str = "uniform",
    ) -> GridworldTask:
        """Loads the map, builds the training MDP and solves the expert (keywords: those of
        :class:`~salnet.experiments.gridworld.GridworldConfig`)."""
        layout = resolve_map(train_map)
        mdp = gw.make_gridworld_mdp(
            layout,
            discount=learning_discount,
            slip=slip,
            initial_scale=mu0_scale_value(mu0_scale),
            start=cast(Start, learning_start),
            horizon=learning_horizon,
        )
        expert = gw.expert_policy(
            layout, discount=expert_discount, slip=slip, true_weights=true_weights
        )
        return cls(str(train_map), layout, mdp, expert, float(slip))

    @classmethod
    def from_config(cls, config: GridworldConfig) -> GridworldTask:
        """The task of an ``env=gridworld`` config."""
        return cls.build(
            train_map=config.train_map,
            slip=config.slip,
            expert_discount=config.expert_discount,
            true_weights=config.true_weights,
            learning_discount=config.learning_discount,
            learning_horizon=config.learning_horizon,
            mu0_scale=config.mu0_scale,
            learning_start=config.learning_start,
        )

    def demonstration(self) -> Demonstration:
        """The expert's whole policy on :attr:`mdp` (sec. 4.1)."""
        return Demonstration.full(self.mdp, self.expert)

    @cached_property
    def plan_mdp(self) -> StructuredMDP:
        """The noise-free training map as a test MDP (free start states, the map's default
        discount): where :func:`~salnet.experiments.gridworld.training_policy` plans."""
        return gw.make_gridworld_mdp(self.layout, slip=self.slip, start="free")
