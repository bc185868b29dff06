"""The ``env=gridworld`` config (:class:`GridworldConfig`) and its Fig. 2 protocol
(:class:`GridworldEvalConfig`, under ``env.eval``) of Boularias, Kroemer & Peters (2012),
section 4.1.

Both dataclasses check every value in ``__post_init__``, so building one (directly, or through
``OmegaConf.to_object`` at start-up) fails with a ``ValueError`` naming the setting; what needs
a file (the maps) is checked by :meth:`GridworldEnv.validate
<salnet.experiments.gridworld.GridworldEnv.validate>`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

from salnet.checks import check_choice, check_discount, check_finite, check_positive_int
from salnet.envs import gridworld as gw
from salnet.envs.noise import GridworldNoise
from salnet.experiments.schema import check_finite_fields

__all__ = [
    "EXPERT_MAX_ITER",
    "EXPERT_TOL",
    "MAX_MU0_SCALE",
    "GridworldConfig",
    "GridworldEvalConfig",
    "NoiseMode",
    "NoisePool",
    "Start",
    "check_eval_sizes",
    "check_expert_discount",
    "mu0_scale_value",
]

#: the choices of ``noise_mode``, ``noise_pool`` and the start states (``start``,
#: ``learning_start``), as :mod:`salnet.envs.gridworld` types them.
NoiseMode = Literal["uniform", "additive"]
NoisePool = Literal["free", "all"]
Start = Literal["uniform", "free"]

#: largest ``mu0_scale`` (beyond it occupancy measures and objectives overflow float64).
MAX_MU0_SCALE = 1e12
#: relative tolerance and sweep limit of the expert's value iteration (:func:`gw.optimal_q`).
EXPERT_TOL, EXPERT_MAX_ITER = 1e-12, 100_000


def mu0_scale_value(value: str | float) -> Literal["states"] | float:
    """``mu0_scale`` parsed: ``"states"`` (``mu0 = 1`` per start state, the paper's) or the
    total initial mass as a float in ``(0, MAX_MU0_SCALE]``.

    Raises:
        ValueError: naming ``mu0_scale`` and the value.
    """
    if isinstance(value, str):
        if value == "states":
            return "states"
        try:
            value = float(value)
        except ValueError:
            raise ValueError(
                f"mu0_scale: expected 'states' or a positive number, got {value!r}"
            ) from None
    if not (math.isfinite(value) and 0 < value <= MAX_MU0_SCALE):
        raise ValueError(
            f"mu0_scale: expected 'states' or a positive number up to {MAX_MU0_SCALE:g} (the "
            f"total initial mass; occupancies and the objective scale with it), got {value!r}"
        )
    return float(value)


def check_expert_discount(gamma: float) -> None:
    """Refuses an expert discount whose value iteration cannot converge within its sweep limit
    (about ``log(tol) / log(gamma)`` sweeps, i.e. ~28 effective horizons ``1 / (1 - gamma)``)."""
    if gamma <= 0:
        return
    needed = math.log(EXPERT_TOL) / math.log(gamma)
    if needed > EXPERT_MAX_ITER:
        top = math.exp(math.log(EXPERT_TOL) / EXPERT_MAX_ITER)
        raise ValueError(
            f"env.expert_discount: {gamma!r} means an effective horizon 1/(1-gamma) = "
            f"{1 / (1 - gamma):.3g} steps, and the expert's value iteration would need "
            f"~{needed:.3g} "
            f"sweeps (limit {EXPERT_MAX_ITER}); use at most {math.floor(top * 1e4) / 1e4} "
            "(horizon ~3600; paper: 0.95)"
        )


def check_eval_sizes(
    *,
    maps: Sequence[object],
    noise_levels: Sequence[float],
    noise_draws: int,
    num_trials: int,
    trial_length: int,
    plan_horizon: int,
    prefix: str = "",
) -> None:
    """The Fig. 2 protocol's sizes and levels (the maps themselves: :func:`check_gridworld_eval
    <salnet.experiments.gridworld.protocol.check_gridworld_eval>`).

    Raises:
        ValueError: naming the setting (with ``prefix``, e.g. ``env.eval.``).
    """
    levels = [float(p) for p in noise_levels]
    if not levels or any(not 0.0 <= p <= 1.0 for p in levels):
        raise ValueError(f"{prefix}noise_levels: expected a non-empty list in [0, 1], got {levels}")
    if not maps:
        raise ValueError(f"{prefix}maps: expected at least one test map")
    check_positive_int(f"{prefix}noise_draws", noise_draws)
    check_positive_int(f"{prefix}plan_horizon", plan_horizon)
    if check_positive_int(f"{prefix}num_trials", num_trials) < noise_draws:
        raise ValueError(
            f"{prefix}num_trials: expected at least one trial per draw, got {num_trials} trials "
            f"for {noise_draws} draws"
        )
    if not 1 <= check_positive_int(f"{prefix}trial_length", trial_length) <= plan_horizon:
        raise ValueError(
            f"{prefix}trial_length: expected 1 <= trial_length <= plan_horizon ({plan_horizon}), "
            f"got {trial_length}"
        )


@dataclass
class GridworldEvalConfig:
    """The Fig. 2(e, f) protocol (``env.eval``; keywords of
    :func:`~salnet.experiments.gridworld.evaluate_gridworld`).

    Attributes:
        maps: test maps, shipped names or paths.
        noise_levels: fractions of noised cells in [0, 1].
        noise_draws: independent noise maps per (map, level).
        noise_amplitude, noise_mode, noise_pool: noised cells get ``U[0, noise_amplitude]``
            (paper: 0.2), replacing (``uniform``) or added to (``additive``) ``phi2``; the cells
            that may be noised: ``free`` (non-bad) or ``all``.
        num_trials: Monte Carlo trials per (map, level), split evenly over the draws
            (paper: 10^5).
        trial_length: steps per trial (paper: 50); at most ``plan_horizon``.
        plan_horizon: planning horizon H of Algorithm 2 (paper: 50).
        start: trial start states, ``free`` (non-bad cells) or ``uniform`` (every cell).
        figure_noise_levels: levels at which policy-arrow figures are drawn (first draw).
        robust_levels: the noise levels ``planner=robust`` expects and validates on, on noised
            copies of the training map (:class:`salnet.envs.noise.GridworldNoise` with this
            protocol's amplitude, mode and pool; seeds disjoint from the evaluation's).

    Raises:
        ValueError: at construction, naming the first bad setting (``env.eval.<key>``).
    """

    maps: list[str] = field(default_factory=lambda: ["test1", "test2"])
    noise_levels: list[float] = field(
        default_factory=lambda: [round(0.1 * k, 1) for k in range(11)]
    )
    noise_draws: int = 10
    noise_amplitude: float = 0.2
    noise_mode: str = "uniform"
    noise_pool: str = "free"
    num_trials: int = 100_000
    trial_length: int = 50
    plan_horizon: int = 50
    start: str = "free"
    figure_noise_levels: list[float] = field(default_factory=lambda: [0.0, 0.5, 1.0])
    robust_levels: list[float] = field(default_factory=lambda: [0.4, 0.6, 0.8, 1.0])

    def __post_init__(self) -> None:
        prefix = "env.eval."
        check_finite_fields(self, prefix)
        check_eval_sizes(
            maps=self.maps,
            noise_levels=self.noise_levels,
            noise_draws=self.noise_draws,
            num_trials=self.num_trials,
            trial_length=self.trial_length,
            plan_horizon=self.plan_horizon,
            prefix=prefix,
        )
        if not (math.isfinite(self.noise_amplitude) and self.noise_amplitude >= 0):
            raise ValueError(
                f"{prefix}noise_amplitude: expected a finite number >= 0 (paper: 0.2), "
                f"got {self.noise_amplitude!r}"
            )
        bad = [p for p in self.figure_noise_levels if not 0.0 <= float(p) <= 1.0]
        if bad:
            raise ValueError(f"{prefix}figure_noise_levels: expected levels in [0, 1], got {bad}")
        check_choice(f"{prefix}noise_mode", self.noise_mode, ("uniform", "additive"))
        check_choice(f"{prefix}noise_pool", self.noise_pool, ("free", "all"))
        check_choice(f"{prefix}start", self.start, ("free", "uniform"))
        self.noise_model()  # robust_levels with the noise settings

    def noise_model(self) -> GridworldNoise:
        """The Fig. 2 noise (amplitude, mode, pool) at ``robust_levels``: what
        ``planner=robust`` validates on (:class:`salnet.envs.noise.GridworldNoise`)."""
        return GridworldNoise(
            amplitude=self.noise_amplitude,
            mode=self.noise_mode,
            pool=self.noise_pool,
            levels=tuple(self.robust_levels),
        )


@dataclass
class GridworldConfig:
    """The 10 x 25 slippery gridworld of sec. 4.1 (``env=gridworld``; keywords of
    :func:`~salnet.experiments.gridworld.train_gridworld`).

    Attributes:
        name: ``gridworld``.
        train_map: a shipped map name (``train``, ``test1``, ``test2``) or a path to an ASCII map.
        slip: probability of a uniformly random move (paper: 5%).
        expert_discount: discount of the value-iteration expert.
        true_weights: ``(goal, bad)`` weights of the true reward (paper: 1, -20).
        learning_discount: ``gamma`` of the training MDP (AMN / logreg force 0).
        learning_horizon: ``None`` (discounted) or a finite horizon for learning.
        mu0_scale: ``"states"`` (``mu0 = 1`` on each start state, the paper's) or a number, the
            total initial mass.
        learning_start: training start states, ``"uniform"`` (every state) or ``"free"``.
        fixed_goal_weight: pin ``theta_1`` (goal) to this value, a normalisation; ``None`` learns
            it (the scale is then set by ``method.l2`` when the expert is separable).
        eval: the Fig. 2 protocol.

    Raises:
        ValueError: at construction, naming the first bad setting (``env.<key>``).
    """

    name: str = "gridworld"
    train_map: str = "train"
    slip: float = 0.05
    expert_discount: float = 0.95
    true_weights: list[float] = field(default_factory=lambda: list(gw.TRUE_WEIGHTS))
    learning_discount: float = 0.95
    learning_horizon: int | None = None
    mu0_scale: str = "states"
    learning_start: str = "uniform"
    fixed_goal_weight: float | None = 1.0
    eval: GridworldEvalConfig = field(default_factory=GridworldEvalConfig)

    #: reward features of the gridworld (goal, bad).
    num_features = 2

    def __post_init__(self) -> None:
        check_finite_fields(self, "env.")
        if len(self.true_weights) != self.num_features:
            raise ValueError(
                f"env.true_weights: needs {self.num_features} entries (goal, bad), "
                f"got {list(self.true_weights)}"
            )
        mu0_scale_value(self.mu0_scale)
        check_discount("env.expert_discount", self.expert_discount)
        check_expert_discount(self.expert_discount)
        check_discount(
            "env.learning_discount",
            self.learning_discount,
            allow_one=self.learning_horizon is not None,
        )
        if self.learning_horizon is not None:
            check_positive_int("env.learning_horizon", self.learning_horizon)
        if not 0.0 <= self.slip <= 1.0:
            raise ValueError(f"env.slip: expected a probability in [0, 1], got {self.slip!r}")
        check_choice("env.learning_start", self.learning_start, ("uniform", "free"))
        if self.fixed_goal_weight is not None:
            check_finite("env.fixed_goal_weight", self.fixed_goal_weight)
