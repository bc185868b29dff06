"""Feature-noise models as data: how the reward features of a task are corrupted at test time.

Boularias, Kroemer & Peters (2012), section 4.1 / Fig. 2: "randomly selected states have been
noised, i.e. their values of phi_2 were altered to values uniformly sampled from [0, 0.2]". A
noise model turns a clean :class:`~salnet.model.mdp.StructuredMDP` into a noised copy (same
dynamics, graph and ``mu0``; only ``features`` change) at a noise *level* ``p`` (the fraction of
eligible states that are noised), from an explicit ``np.random.Generator``. The robust planner
(:class:`salnet.planning.robust.RobustPlanner`) draws noised copies of the *training* task from a
noise model to choose its plan-time settings; the noise model is the user's declaration of what
test-time noise to expect, and ``levels`` the levels it expects.

* :class:`GridworldNoise`: the gridworld's spurious-bad-feature noise, exactly
  :func:`salnet.envs.gridworld.add_noise` (same draw for the same generator);
* :class:`FeatureNoise`: a generic model for any tabular MDP: additive uniform / Gaussian
  noise, uniform replacement or indicator flips on chosen features, on a fraction of the states
  (all of them, or those where the features are 0: "safe" states that acquire a spurious value).

Every model has ``settings()`` (JSON-friendly, for run records) and :func:`noise_from_settings`
rebuilds it.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any, ClassVar

import numpy as np

from salnet.model.mdp import StructuredMDP

__all__ = [
    "DEFAULT_LEVELS",
    "NOISE_MODELS",
    "FeatureNoise",
    "GridworldNoise",
    "NoiseModel",
    "noise_from_settings",
]

#: default levels a noise model expects (the high-noise half of Fig. 2 plus its middle).
DEFAULT_LEVELS: tuple[float, ...] = (0.4, 0.6, 0.8, 1.0)


def _check_levels(levels: Sequence[float]) -> tuple[float, ...]:
    try:
        out = tuple(float(p) for p in levels)
    except (TypeError, ValueError):
        raise ValueError(f"levels: expected a list of numbers in [0, 1], got {levels!r}") from None
    if not out or any(not (0.0 <= p <= 1.0) for p in out):
        raise ValueError(f"levels: expected a non-empty list of numbers in [0, 1], got {list(out)}")
    return out


def _off_reference(mdp: StructuredMDP, reference: StructuredMDP, ks: Sequence[int]) -> np.ndarray:
    """(P, len(ks)) bool: ``mdp``'s value of each feature in ``ks`` is none of the values
    ``reference`` takes in that feature (exact comparison)."""
    if any(not 0 <= k < min(mdp.num_features, reference.num_features) for k in ks):
        raise ValueError(
            f"features: {list(ks)} outside the MDP's {mdp.num_features} or the reference's "
            f"{reference.num_features} features"
        )
    phi = mdp.features.detach().cpu().numpy()
    ref = reference.features.detach().cpu().numpy()
    return np.stack([~np.isin(phi[:, k], np.unique(ref[:, k])) for k in ks], axis=1)


def _state_values(mdp: StructuredMDP, k: int) -> tuple[np.ndarray, np.ndarray]:
    """``(values (S,), constant (S,) bool)``: feature ``k`` at each state's first pair, and
    whether it is the same on every pair of the state."""
    phi = mdp.features[:, k].detach().cpu().numpy()
    ptr = mdp.state_ptr.cpu().numpy()
    first = phi[ptr[:-1]]
    lo = np.minimum.reduceat(phi, ptr[:-1])
    hi = np.maximum.reduceat(phi, ptr[:-1])
    return first, (lo == hi) & (lo == first)


class NoiseModel(ABC):
    """Interface: ``apply(mdp, level, rng)`` returns a noised copy of ``mdp``.

    Attributes:
        kind: the name in :data:`NOISE_MODELS` and in ``settings()["kind"]``.
        levels: the noise levels the user expects at test time (fractions in [0, 1]).
        features: the reward-feature indices the model changes.
    """

    kind: ClassVar[str]
    levels: tuple[float, ...]

    @property
    @abstractmethod
    def features(self) -> tuple[int, ...]:
        """Indices of the reward features this model changes."""

    @abstractmethod
    def apply(self, mdp: StructuredMDP, level: float, rng: np.random.Generator) -> StructuredMDP:
        """A copy of ``mdp`` whose features are noised at ``level`` with randomness from ``rng``.

        Raises:
            ValueError: for a level outside [0, 1] or an MDP this model does not fit.
        """

    def estimate_level(self, mdp: StructuredMDP, reference: StructuredMDP) -> float | None:
        """The noise level of ``mdp`` as this model would have noised it: the fraction of the
        pool's units whose noised features take a value the clean ``reference`` (the training
        task) never takes; ``None`` where the model's noise cannot be told from clean values
        (the default, and ``flip``). Reads features only, never a reward.

        It assumes the test task's clean values of the noised features are among the
        reference's (the gridworld's {0, 1}; the same toy_text env); a test task with other
        clean values reads as noised.
        """
        del mdp, reference
        return None

    def settings(self) -> dict[str, Any]:
        """JSON-friendly description (``kind`` and every field); :func:`noise_from_settings`
        rebuilds the model from it."""
        out = {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}  # type: ignore[call-overload]
        return {"kind": self.kind, **out}


@dataclass
class GridworldNoise(NoiseModel):
    """The spurious-bad-feature noise of section 4.1 (:func:`salnet.envs.gridworld.add_noise`).

    ``round(p * |pool|)`` states drawn without replacement from the pool (``free``: states whose
    bad feature is below 1; ``all``: every state) get ``U[0, amplitude]`` (``mode="uniform"``)
    or ``phi + U[0, amplitude]`` (``"additive"``) in feature ``feature`` (on every action).
    For a gridworld MDP the draw is exactly ``add_noise(layout, p, rng, ...)``'s.

    Attributes:
        amplitude, mode, pool: as in :func:`~salnet.envs.gridworld.add_noise` (paper: 0.2,
            ``uniform``, ``free``).
        levels: the levels expected at test time.
        feature: index of the bad-region feature (the gridworld's ``phi2``: 1).
    """

    kind: ClassVar[str] = "gridworld"
    amplitude: float = 0.2
    mode: str = "uniform"
    pool: str = "free"
    levels: tuple[float, ...] = DEFAULT_LEVELS
    feature: int = 1

    def __post_init__(self) -> None:
        self.levels = _check_levels(self.levels)
        if not (math.isfinite(self.amplitude) and self.amplitude >= 0):
            raise ValueError(f"amplitude: expected a finite number >= 0, got {self.amplitude!r}")
        if self.mode not in ("uniform", "additive"):
            raise ValueError(f"mode: expected 'uniform' or 'additive', got {self.mode!r}")
        if self.pool not in ("free", "all"):
            raise ValueError(f"pool: expected 'free' or 'all', got {self.pool!r}")

    @property
    def features(self) -> tuple[int, ...]:
        return (int(self.feature),)

    def apply(self, mdp: StructuredMDP, level: float, rng: np.random.Generator) -> StructuredMDP:
        from salnet.envs.gridworld import add_noise

        k = int(self.feature)
        if not 0 <= k < mdp.num_features:
            raise ValueError(f"feature: {k} is outside the MDP's {mdp.num_features} features")
        values, constant = _state_values(mdp, k)
        if not constant.all():
            s = int(np.flatnonzero(~constant)[0])
            raise ValueError(
                f"GridworldNoise: feature {k} differs between the actions of state {s}; it "
                "needs a state feature (use FeatureNoise(per='pair') otherwise)"
            )
        noised = add_noise(
            values.reshape(1, -1),
            float(level),
            rng,
            amplitude=self.amplitude,
            mode=self.mode,  # type: ignore[arg-type]
            pool=self.pool,  # type: ignore[arg-type]
        ).ravel()
        phi = mdp.features.detach().cpu().numpy().copy()
        phi[:, k] = noised[mdp.pair_state.cpu().numpy()]
        return mdp.with_features(phi)

    def estimate_level(self, mdp: StructuredMDP, reference: StructuredMDP) -> float | None:
        """Noised states (feature value not in ``reference``'s) over the pool (``free``: the
        noised states and the clean ones below 1; ``all``: every state); 0 for an empty pool;
        ``None`` for ``amplitude = 0`` (invisible noise)."""
        if self.amplitude == 0:
            return None
        k = int(self.feature)
        off_pair = _off_reference(mdp, reference, (k,))[:, 0]
        ps = mdp.pair_state.cpu().numpy()
        off = np.zeros(mdp.num_states, dtype=bool)
        np.logical_or.at(off, ps, off_pair)
        if self.pool == "all":
            pool = mdp.num_states
        else:
            values, _ = _state_values(mdp, k)
            pool = int(off.sum() + np.sum(~off & (values < 1)))
        return float(off.sum() / pool) if pool else 0.0


_FEATURE_MODES = ("add_uniform", "add_gaussian", "replace_uniform", "flip")
_POOLS = ("all", "zero")


class FeatureNoise(NoiseModel):
    """Generic feature noise on any tabular :class:`StructuredMDP`.

    At level ``p``, ``round(p * |pool|)`` units (states, or pairs with ``per="pair"``) are drawn
    without replacement from the pool and each of their features in ``features`` becomes:

    * ``add_uniform``: ``phi + U[low, high]``;
    * ``add_gaussian``: ``phi + N(0, scale^2)``;
    * ``replace_uniform``: ``U[low, high]`` (the paper's gridworld noise);
    * ``flip``: ``1 - phi`` (a spurious indicator: 0 becomes 1 and 1 becomes 0).

    With ``per="state"`` one value per state is drawn and written on every pair of the state.
    The pool: ``all`` units, or ``zero``: units where every listed feature is 0 on every pair of
    the unit (the "safe" states, which then carry a spurious value: the toy_text noise of
    ``bench/structure_benefit.py`` is ``FeatureNoise(features=(k,), pool="zero")``).

    Attributes:
        features: reward-feature indices to noise.
        mode: one of ``add_uniform``, ``add_gaussian``, ``replace_uniform``, ``flip``.
        low, high: the uniform range; scale: the Gaussian standard deviation.
        pool: ``all`` or ``zero``.
        per: ``state`` or ``pair``.
        levels: the levels expected at test time.
    """

    kind: ClassVar[str] = "feature"

    def __init__(
        self,
        features: Sequence[int] = (0,),
        mode: str = "add_uniform",
        low: float = 0.0,
        high: float = 0.2,
        scale: float = 0.1,
        pool: str = "zero",
        per: str = "state",
        levels: Sequence[float] = DEFAULT_LEVELS,
    ) -> None:
        try:
            self.features_ = tuple(int(k) for k in features)
        except (TypeError, ValueError):
            raise ValueError(f"features: expected a list of indices, got {features!r}") from None
        if not self.features_ or len(set(self.features_)) != len(self.features_):
            raise ValueError(f"features: expected distinct indices, got {list(self.features_)}")
        if mode not in _FEATURE_MODES:
            raise ValueError(f"mode: expected one of {_FEATURE_MODES}, got {mode!r}")
        if pool not in _POOLS:
            raise ValueError(f"pool: expected one of {_POOLS}, got {pool!r}")
        if per not in ("state", "pair"):
            raise ValueError(f"per: expected 'state' or 'pair', got {per!r}")
        if not (math.isfinite(low) and math.isfinite(high) and low <= high):
            raise ValueError(f"low, high: expected finite low <= high, got {low!r}, {high!r}")
        if not (math.isfinite(scale) and scale >= 0):
            raise ValueError(f"scale: expected a finite number >= 0, got {scale!r}")
        self.mode, self.low, self.high, self.scale = mode, float(low), float(high), float(scale)
        self.pool, self.per, self.levels = pool, per, _check_levels(levels)

    @property
    def features(self) -> tuple[int, ...]:
        return self.features_

    def settings(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "features": list(self.features_),
            "mode": self.mode,
            "low": self.low,
            "high": self.high,
            "scale": self.scale,
            "pool": self.pool,
            "per": self.per,
            "levels": list(self.levels),
        }

    def apply(self, mdp: StructuredMDP, level: float, rng: np.random.Generator) -> StructuredMDP:
        if not 0.0 <= float(level) <= 1.0:
            raise ValueError(f"level: expected a fraction in [0, 1], got {level!r}")
        ks = np.asarray(self.features_, dtype=np.int64)
        if ks.min() < 0 or ks.max() >= mdp.num_features:
            raise ValueError(
                f"features: {list(self.features_)} outside the MDP's {mdp.num_features} features"
            )
        phi = mdp.features.detach().cpu().numpy().copy()
        ps = mdp.pair_state.cpu().numpy()
        zero_pair = np.all(phi[:, ks] == 0, axis=1)  # (P,)
        if self.per == "state":
            units = mdp.num_states
            zero = np.ones(units, dtype=bool)
            np.logical_and.at(zero, ps, zero_pair)
            unit_of_pair = ps
        else:
            units = mdp.num_pairs
            zero = zero_pair
            unit_of_pair = np.arange(mdp.num_pairs)
        candidates = np.arange(units) if self.pool == "all" else np.flatnonzero(zero)
        n = round(float(level) * len(candidates))
        chosen = rng.choice(candidates, size=n, replace=False)
        if self.mode in ("add_uniform", "replace_uniform"):
            draw = rng.uniform(self.low, self.high, size=(n, len(ks)))
        elif self.mode == "add_gaussian":
            draw = rng.normal(0.0, self.scale, size=(n, len(ks)))
        else:
            draw = np.zeros((n, len(ks)))
        value = np.zeros((units, len(ks)))
        hit = np.zeros(units, dtype=bool)
        value[chosen], hit[chosen] = draw, True
        rows = np.flatnonzero(hit[unit_of_pair])
        sub = phi[np.ix_(rows, ks)]
        v = value[unit_of_pair[rows]]
        if self.mode == "replace_uniform":
            sub = v
        elif self.mode == "flip":
            sub = 1.0 - sub
        else:
            sub = sub + v
        phi[np.ix_(rows, ks)] = sub
        return mdp.with_features(phi)

    def estimate_level(self, mdp: StructuredMDP, reference: StructuredMDP) -> float | None:
        """Noised units (a listed feature's value not in ``reference``'s on some pair of the
        unit) over the pool (``zero``: the noised units and the clean all-zero ones; ``all``:
        every unit); 0 for an empty pool; ``None`` for ``flip`` (a flipped indicator takes a
        clean value) and for noise of zero width."""
        if self.mode == "flip" or (
            self.scale == 0 if self.mode == "add_gaussian" else self.low == self.high
        ):
            return None
        off_pair = _off_reference(mdp, reference, self.features_).any(axis=1)
        phi = mdp.features.detach().cpu().numpy()
        zero_pair = np.all(phi[:, list(self.features_)] == 0, axis=1)
        if self.per == "state":
            ps = mdp.pair_state.cpu().numpy()
            off = np.zeros(mdp.num_states, dtype=bool)
            np.logical_or.at(off, ps, off_pair)
            zero = np.ones(mdp.num_states, dtype=bool)
            np.logical_and.at(zero, ps, zero_pair)
        else:
            off, zero = np.asarray(off_pair), np.asarray(zero_pair)
        pool = len(off) if self.pool == "all" else int(off.sum() + np.sum(~off & zero))
        return float(off.sum() / pool) if pool else 0.0


NOISE_MODELS: dict[str, type[NoiseModel]] = {
    GridworldNoise.kind: GridworldNoise,
    FeatureNoise.kind: FeatureNoise,
}
"""Noise-model classes by ``kind``."""


def noise_from_settings(settings: Mapping[str, Any]) -> NoiseModel:
    """Rebuilds a noise model from its ``settings()`` (or a config mapping with ``kind``).

    Raises:
        ValueError: for an unknown kind or bad fields.
    """
    s = dict(settings)
    kind = s.pop("kind", None)
    if kind not in NOISE_MODELS:
        raise ValueError(f"noise model kind: expected one of {sorted(NOISE_MODELS)}, got {kind!r}")
    try:
        return NOISE_MODELS[kind](**s)
    except TypeError as exc:
        raise ValueError(f"noise model {kind!r}: {exc}") from None
