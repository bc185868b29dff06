"""The Fig. 2(e, f) evaluation protocol of the gridworld experiment (paper sec. 4.1).

On each test map, for each noise level ``p``, ``noise_draws`` noisy ``phi2`` maps are drawn
(:func:`~salnet.envs.gridworld.add_noise`); the learned reward over the *noisy* features is
planned with Algorithm 2 (alpha-expansion for SAL) and the plan scored with the *noise-free*
true reward: Monte Carlo trials of length 50 with ``gamma = 1``
(:func:`~salnet.evaluation.rollout.simulate`) and the exact expectation
(:func:`~salnet.evaluation.rollout.exact_expected_return`). One draw is public:
:func:`noise_draw` builds it, :func:`score_on_draw` scores a model on it (what the studies
reuse to score several models on the same draws). Statistics and seeds: the package docstring
(:mod:`salnet.experiments.gridworld`).
"""

from __future__ import annotations

import logging
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
from tqdm.auto import tqdm

from salnet.envs import gridworld as gw
from salnet.evaluation.rollout import exact_expected_return, simulate
from salnet.experiments.gridworld.config import NoiseMode, NoisePool, Start, check_eval_sizes
from salnet.experiments.gridworld.task import GridworldTask, check_map, map_label, resolve_map
from salnet.experiments.gridworld.train import model_from_weights
from salnet.experiments.stats import standard_error
from salnet.learning import LearnedModel
from salnet.model.mdp import StructuredMDP
from salnet.planning.planners import Planner, PlanResult, make_planner
from salnet.planning.with_model import plan_with_model as _plan_with_model

logger = logging.getLogger(__name__)

#: the noise levels of Fig. 2(e, f): 0, 10, ..., 100 % of the cells.
DEFAULT_NOISE_LEVELS: tuple[float, ...] = tuple(round(0.1 * k, 1) for k in range(11))

__all__ = [
    "DrawScore",
    "GridworldEvaluation",
    "NoiseDraw",
    "PolicySnapshot",
    "as_planner",
    "check_gridworld_eval",
    "draw_record",
    "evaluate_gridworld",
    "noise_draw",
    "plan_with_model",
    "score_on_draw",
    "task_policy",
    "training_policy",
]


def as_planner(
    planner: str | Planner, options: Mapping[str, Any] | None = None, discount: float | None = 1.0
) -> Planner:
    """``planner`` itself, or the :func:`~salnet.planning.planners.make_planner` planner of that
    name with ``options`` and ``discount``."""
    if isinstance(planner, Planner):
        return planner
    return make_planner(planner, discount=discount, **dict(options or {}))


def plan_with_model(
    model: LearnedModel, mdp: StructuredMDP, planner: Planner, horizon: int
) -> PlanResult:
    """:func:`salnet.planning.plan_with_model` over ``horizon`` steps (the one rule for
    negative edge weights: clipped to 0 with a warning; the planner scores with the model's
    own ``mu0``, which on the gridworld is the maps' ``mu0 = 1`` per state)."""
    return cast(PlanResult, _plan_with_model(model, mdp, planner, horizon=horizon))


def task_policy(
    model: LearnedModel, task: GridworldTask, planner: Planner, plan_horizon: int = 50
) -> tuple[np.ndarray, float]:
    """The learned model's planned first-step policy on the noise-free training map of
    ``task`` (Algorithm 2's ``policy[0]``) and the fraction of states where it equals the
    expert's action."""
    plan = plan_with_model(model, task.plan_mdp, planner, plan_horizon)
    policy = plan.policy[0].cpu().numpy()
    return policy, float(np.mean(policy == task.expert))


def training_policy(
    model: LearnedModel,
    *,
    train_map: str | Path = "train",
    planner: str | Planner = "alpha_expansion",
    plan_horizon: int = 50,
    slip: float = 0.05,
    expert_discount: float = 0.95,
    true_weights: Sequence[float] = gw.TRUE_WEIGHTS,
) -> tuple[gw.GridLayout, np.ndarray, np.ndarray, float]:
    """The learned model's planned first-step policy on the noise-free training map
    (:func:`task_policy` on a task built from these keywords).

    Returns:
        ``(layout, policy (S,), expert (S,), agreement)``, ``agreement`` the fraction of states
        where ``policy[0]`` of Algorithm 2 equals the expert's action.
    """
    task = GridworldTask.build(
        train_map=train_map, slip=slip, expert_discount=expert_discount, true_weights=true_weights
    )
    policy, agreement = task_policy(model, task, as_planner(planner), plan_horizon)
    return task.layout, policy, task.expert, agreement


# ---------------------------------------------------------------------------- one draw
@dataclass(frozen=True)
class PolicySnapshot:
    """The first-step policy planned on one noisy map (for Fig. 2(b-d)-style figures).

    Attributes:
        map: map label; noise: the level; phi2: (H, W) noisy feature; goal: (H, W) goal cells;
        policy: (S,) actions ``policy[0]`` of the plan (first draw).
    """

    map: str
    noise: float
    phi2: np.ndarray
    goal: np.ndarray
    policy: np.ndarray


@dataclass
class GridworldEvaluation:
    """What :func:`evaluate_gridworld` returns.

    Attributes:
        records: one JSON-friendly dict per (map, noise level), see the package docstring.
        snapshots: policies at ``figure_noise_levels``.
    """

    records: list[dict[str, Any]] = field(default_factory=list)
    snapshots: list[PolicySnapshot] = field(default_factory=list)


@dataclass(frozen=True)
class NoiseDraw:
    """One noise draw of the Fig. 2 protocol: the noisy test MDP and its trial seed.

    Attributes:
        map, noise, draw: map label, level and draw index; phi2: (H, W) noisy feature;
        layout: the map; mdp: the test MDP over the noisy features; true_reward: (P,) noise-free
        true reward; trial_seed: seed of the trials' ``torch.Generator`` (common random numbers).
    """

    map: str
    noise: float
    draw: int
    layout: gw.GridLayout
    phi2: np.ndarray
    mdp: Any
    true_reward: torch.Tensor
    trial_seed: int


@dataclass(frozen=True)
class DrawScore:
    """A plan scored on one :class:`NoiseDraw`: Monte Carlo returns, exact expectation, timing,
    the plan's first-step policy and the smallest edge weight (``inf`` without edges)."""

    mean: float
    returns: np.ndarray
    exact: float
    plan_seconds: float
    first_policy: np.ndarray
    min_edge_weight: float


def noise_draw(
    layout: gw.GridLayout,
    *,
    map_label: str,
    noise: float,
    draw: int,
    seed: int = 0,
    noise_amplitude: float = 0.2,
    noise_mode: str = "uniform",
    noise_pool: str = "free",
    start: str = "free",
    slip: float = 0.05,
    true_weights: Sequence[float] = gw.TRUE_WEIGHTS,
) -> NoiseDraw:
    """Draw ``draw`` of level ``noise`` on one map, seeded from ``(seed, map, level, draw)``
    (package docstring), exactly as :func:`evaluate_gridworld` draws it."""
    key = [int(seed), zlib.crc32(map_label.encode()), round(noise * 1e6), int(draw)]
    rng = np.random.default_rng(key)
    phi2 = gw.add_noise(
        layout,
        noise,
        rng,
        amplitude=noise_amplitude,
        mode=cast(NoiseMode, noise_mode),
        pool=cast(NoisePool, noise_pool),
    )
    mdp = gw.make_gridworld_mdp(layout, phi2=phi2, slip=slip, start=cast(Start, start))
    r_true = gw.true_reward(layout, mdp, true_weights=true_weights)
    trial_seed = int(np.random.SeedSequence(key).generate_state(1, np.uint64)[0] >> 1)
    return NoiseDraw(map_label, float(noise), int(draw), layout, phi2, mdp, r_true, trial_seed)


def score_on_draw(
    model: LearnedModel,
    nd: NoiseDraw,
    *,
    planner: Planner,
    plan_horizon: int = 50,
    trial_length: int = 50,
    num_trials: int = 10_000,
) -> DrawScore:
    """Plans with ``model`` on the noisy MDP of ``nd`` and scores the first ``trial_length``
    steps with the noise-free true reward: ``num_trials`` Monte Carlo trials from
    ``nd.trial_seed`` and the exact expectation."""
    plan = plan_with_model(model, nd.mdp, planner, plan_horizon)
    min_w = float("inf")
    if nd.mdp.num_edges:
        with torch.no_grad():
            min_w = float(model.edge_weights_of(nd.mdp).min())
    policy = plan.policy[:trial_length]
    gen = torch.Generator().manual_seed(nd.trial_seed)
    sim = simulate(nd.mdp, policy, nd.true_reward, num_trials=num_trials, generator=gen)
    exact = exact_expected_return(nd.mdp, policy, nd.true_reward)
    return DrawScore(
        float(sim.mean),
        sim.returns.cpu().numpy(),
        float(exact),
        plan.seconds,
        plan.policy[0].cpu().numpy(),
        min_w,
    )


def draw_record(
    scores: Sequence[DrawScore], *, method: str, map_label: str, noise: float
) -> dict[str, Any]:
    """The JSON record of one (map, level) from its per-draw scores (package docstring)."""
    pooled = np.concatenate([s.returns for s in scores])
    means = np.asarray([s.mean for s in scores])
    exacts = np.asarray([s.exact for s in scores])
    return {
        "method": method,
        "map": map_label,
        "noise": float(noise),
        "mean": float(pooled.mean()),
        "stderr": standard_error(pooled),
        "stderr_draws": standard_error(means),
        "exact": float(np.mean(exacts)),
        "exact_stderr_draws": standard_error(exacts),
        "plan_seconds": float(np.mean([s.plan_seconds for s in scores])),
        "num_trials": len(pooled),
        "noise_draws": len(scores),
        # negative learned edge weights are planned as 0 (Potts planners need w >= 0)
        "edge_weights_clipped": bool(min(s.min_edge_weight for s in scores) < 0),
        # per-draw Monte Carlo means, for paired comparisons across methods (common random
        # numbers: draw d is the same noise map and trials for every method)
        "draw_means": [float(x) for x in means],
    }


def check_gridworld_eval(
    *,
    maps: Sequence[Any],
    noise_levels: Sequence[float],
    noise_draws: int,
    num_trials: int,
    trial_length: int,
    plan_horizon: int,
    prefix: str = "",
) -> None:
    """Checks of the Fig. 2 protocol: sizes and levels valid
    (:func:`~salnet.experiments.gridworld.config.check_eval_sizes`) and every map resolves.

    Raises:
        ValueError: naming the setting (with ``prefix``, e.g. ``env.eval.``).
    """
    check_eval_sizes(
        maps=maps,
        noise_levels=noise_levels,
        noise_draws=noise_draws,
        num_trials=num_trials,
        trial_length=trial_length,
        plan_horizon=plan_horizon,
        prefix=prefix,
    )
    for m in maps:
        check_map(f"{prefix}maps", m)


# ---------------------------------------------------------------------------- Fig. 2(e, f)
@dataclass(frozen=True)
class _Protocol:
    """The settings of one :func:`evaluate_gridworld` call shared by every (map, level)."""

    planner: Planner
    noise_draws: int
    per_draw: int
    plan_horizon: int
    trial_length: int
    draw_options: dict[str, Any]
    figure_levels: frozenset[float]
    seed: int


def _evaluate_level(
    model: LearnedModel,
    layout: gw.GridLayout,
    name: str,
    p: float,
    proto: _Protocol,
    out: GridworldEvaluation,
    bar: Any,
) -> list[DrawScore]:
    """The ``noise_draws`` scores of one (map, level); the first draw's policy is kept in
    ``out.snapshots`` at a figure level."""
    scores = []
    for d in range(proto.noise_draws):
        nd = noise_draw(
            layout, map_label=name, noise=p, draw=d, seed=proto.seed, **proto.draw_options
        )
        sc = score_on_draw(
            model,
            nd,
            planner=proto.planner,
            plan_horizon=proto.plan_horizon,
            trial_length=proto.trial_length,
            num_trials=proto.per_draw,
        )
        scores.append(sc)
        if d == 0 and round(p, 9) in proto.figure_levels:
            out.snapshots.append(
                PolicySnapshot(name, p, nd.phi2, layout.goal.copy(), sc.first_policy)
            )
        bar.update(1)
    return scores


def _log_record(rec: Mapping[str, Any], writer: Any) -> None:
    name, p = rec["map"], rec["noise"]
    logger.info(
        "%s %s noise %.0f%%: %.4f +- %.4f (exact %.4f)",
        rec["method"],
        name,
        100 * p,
        rec["mean"],
        rec["stderr"],
        rec["exact"],
    )
    if writer is not None:
        step = round(100 * p)
        writer.add_scalar(f"eval/{name}/mean", rec["mean"], step)
        writer.add_scalar(f"eval/{name}/exact", rec["exact"], step)
        writer.add_scalar(f"eval/{name}/stderr", rec["stderr"], step)
        writer.add_scalar(f"plan/{name}/seconds", rec["plan_seconds"], step)
        writer.add_scalar("plan/seconds", rec["plan_seconds"], step)


def evaluate_gridworld(
    model: LearnedModel | tuple[Sequence[float], Sequence[float]],
    *,
    maps: Sequence[str | Path] = ("test1", "test2"),
    noise_levels: Sequence[float] = DEFAULT_NOISE_LEVELS,
    noise_draws: int = 10,
    noise_amplitude: float = 0.2,
    noise_mode: str = "uniform",
    noise_pool: str = "free",
    planner: str | Planner = "alpha_expansion",
    planner_options: Mapping[str, Any] | None = None,
    plan_horizon: int = 50,
    plan_discount: float | None = 1.0,
    num_trials: int = 100_000,
    trial_length: int = 50,
    start: str = "free",
    slip: float = 0.05,
    true_weights: Sequence[float] = gw.TRUE_WEIGHTS,
    figure_noise_levels: Sequence[float] = (),
    method: str | None = None,
    seed: int = 0,
    writer: Any = None,
    progress: bool = True,
) -> GridworldEvaluation:
    """Average true reward of the learned model's plans versus feature noise (Fig. 2(e, f)).

    Args:
        model: a :class:`LearnedModel` or ``(theta, lambda)`` (empty lambda: no structure).
        maps: test maps (shipped names or paths).
        noise_levels: fractions ``p`` in [0, 1] of noised cells.
        noise_draws: D noise maps per (map, level).
        noise_amplitude, noise_mode, noise_pool: ``amplitude``, ``mode`` and ``pool`` of
            :func:`~salnet.envs.gridworld.add_noise`.
        planner: a :class:`~salnet.planning.planners.Planner`, or a
            :func:`~salnet.planning.planners.make_planner` name built with ``planner_options``
            and ``discount=plan_discount`` (paper: 1).
        plan_horizon: H of Algorithm 2 (paper: 50).
        num_trials: trials per (map, level), split evenly over the draws (paper: 10^5).
        trial_length: steps per trial (paper: 50); the first ``trial_length`` steps of the plan.
        start: trial start states, ``"free"`` or ``"uniform"``.
        slip, true_weights: test dynamics and the true reward.
        figure_noise_levels: levels whose first-draw policy is kept in ``snapshots``.
        method: label of the records (default ``model.method``).
        seed: common random numbers (package docstring).
        writer: optional SummaryWriter: ``eval/<map>/mean``, ``eval/<map>/exact`` and
            ``plan/seconds`` with the noise percentage as step.
        progress: tqdm progress bar over (map, level, draw).

    Returns:
        :class:`GridworldEvaluation`.

    Raises:
        ValueError: for bad sizes or levels, an unknown planner, ``trial_length > plan_horizon``
            or negative edge weights (the planner's message).
    """
    if not isinstance(model, LearnedModel):
        theta, lam = model
        model = model_from_weights(theta, lam, method=method or "weights")
    label = method or model.method
    check_gridworld_eval(
        maps=maps,
        noise_levels=noise_levels,
        noise_draws=noise_draws,
        num_trials=num_trials,
        trial_length=trial_length,
        plan_horizon=plan_horizon,
    )
    levels = [float(p) for p in noise_levels]
    proto = _Protocol(
        planner=as_planner(planner, planner_options, plan_discount),
        noise_draws=noise_draws,
        per_draw=num_trials // noise_draws,
        plan_horizon=plan_horizon,
        trial_length=trial_length,
        draw_options={
            "noise_amplitude": noise_amplitude,
            "noise_mode": noise_mode,
            "noise_pool": noise_pool,
            "start": start,
            "slip": slip,
            "true_weights": true_weights,
        },
        figure_levels=frozenset(round(float(p), 9) for p in figure_noise_levels),
        seed=seed,
    )
    out = GridworldEvaluation()
    bar = tqdm(
        total=len(maps) * len(levels) * noise_draws,
        desc=f"eval {label}",
        disable=not progress,
        leave=False,
    )
    for map_ref in maps:
        layout = resolve_map(map_ref)
        name = map_label(map_ref)
        for p in levels:
            scores = _evaluate_level(model, layout, name, p, proto, out, bar)
            rec = draw_record(scores, method=label, map_label=name, noise=p)
            out.records.append(rec)
            _log_record(rec, writer)
    bar.close()
    return out
