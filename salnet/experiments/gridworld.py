"""The gridworld experiment of Boularias, Kroemer & Peters (2012), section 4.1 and Fig. 2, and
its ``env=gridworld`` plug-in (:class:`GridworldEnv`, config :class:`GridworldConfig` with the
Fig. 2 protocol :class:`GridworldEvalConfig` under ``env.eval``).

Protocol (every choice the paper leaves open is a keyword argument):

1. **Train** (:func:`train_gridworld`): the expert is the value-iteration optimal policy of the
   training map (Fig. 2(a)) under ``R = phi1 - 20 phi2``; the whole policy is demonstrated and a
   learner (SAL, MaxEnt, AMN, logistic regression: Table 1; or MCE IRL) fits ``theta`` (and
   ``lambda``) by L-BFGS on the one-state-deviation neighbourhood.
2. **Evaluate** (:func:`evaluate_gridworld`): on each test map, for each noise level ``p``, draw
   ``noise_draws`` noisy ``phi2`` maps (:func:`~salnet.envs.gridworld.add_noise`), plan with
   Algorithm 2 (alpha-expansion for SAL) on the learned reward over the *noisy* features, and
   score the plan with the *noise-free* true reward: Monte Carlo trials of length 50 with
   ``gamma = 1`` (:func:`~salnet.evaluation.rollout.simulate`) and the exact expectation
   (:func:`~salnet.evaluation.rollout.exact_expected_return`). One draw is public:
   :func:`noise_draw` builds it, :func:`score_on_draw` scores a model on it (what the
   benchmarks reuse to score several models on the same draws).

Statistics of one (map, level) record, with ``D`` draws of ``n = num_trials // D`` trials:

* ``mean``: the mean over all ``D n`` trials (= the mean of the per-draw means);
* ``stderr``: the standard error of that pooled mean, ``std(all returns) / sqrt(D n)``. It
  includes the between-draw spread in the pooled variance, but treats trials as independent;
* ``stderr_draws``: ``std(per-draw means) / sqrt(D)``, the standard error over noise draws, the
  honest one for "expected return under the noise distribution" (``nan`` for ``D = 1``);
* ``exact`` / ``exact_stderr_draws``: the same for the exact expectations (no Monte Carlo error,
  so ``exact_stderr_draws`` is the pure between-draw standard error).

Common random numbers: the noise map of draw ``d`` at level ``p`` of map ``m`` comes from
``np.random.default_rng([seed, crc32(m), round(1e6 p), d])`` and the trials from a
``torch.Generator`` seeded from the same key, so two methods evaluated with the same seed see
identical noise maps, start states and transition uniforms.
"""

from __future__ import annotations

import logging
import math
import time
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from tqdm.auto import tqdm

from salnet.api import learn
from salnet.checks import check_choice, check_discount, check_positive_int
from salnet.envs import gridworld as gw
from salnet.envs.noise import GridworldNoise
from salnet.evaluation.rollout import exact_expected_return, simulate
from salnet.experiments.registry import ExperimentEnv, planner_protocol, register_env
from salnet.experiments.runs import safe_name, save_figure, write_json
from salnet.experiments.stats import standard_error
from salnet.learning import LEARNERS, Demonstration, LearnedModel
from salnet.model.kernels import LinearEdgeWeights, LinearReward
from salnet.planning.planners import Planner, make_planner
from salnet.planning.with_model import plan_with_model as _plan_with_model

if TYPE_CHECKING:
    from matplotlib.figure import Figure

logger = logging.getLogger(__name__)

__all__ = [
    "DrawScore",
    "GridworldConfig",
    "GridworldEnv",
    "GridworldEvalConfig",
    "GridworldEvaluation",
    "NoiseDraw",
    "PolicySnapshot",
    "check_gridworld_eval",
    "check_map",
    "draw_record",
    "error_bar",
    "evaluate_gridworld",
    "model_from_weights",
    "noise_curve_figure",
    "noise_draw",
    "plan_with_model",
    "resolve_map",
    "score_on_draw",
    "snapshot_figure",
    "train_gridworld",
    "training_policy",
]


# ---------------------------------------------------------------------------- helpers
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


def _map_label(layout: gw.GridLayout, ref: str | Path) -> str:
    ref = str(ref)
    return ref if ref in gw.SHIPPED_MAPS else Path(ref).stem


def _mu0_scale(value: str | float) -> str | float:
    if isinstance(value, str):
        if value == "states":
            return value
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


#: largest ``mu0_scale`` (beyond it occupancy measures and objectives overflow float64).
MAX_MU0_SCALE = 1e12
#: relative tolerance and sweep limit of the expert's value iteration (:func:`gw.optimal_q`).
_EXPERT_TOL, _EXPERT_MAX_ITER = 1e-12, 100_000


def _check_expert_discount(gamma: float) -> None:
    """Refuses an expert discount whose value iteration cannot converge within its sweep limit
    (about ``log(tol) / log(gamma)`` sweeps, i.e. ~28 effective horizons ``1 / (1 - gamma)``)."""
    if gamma <= 0:
        return
    needed = math.log(_EXPERT_TOL) / math.log(gamma)
    if needed > _EXPERT_MAX_ITER:
        top = math.exp(math.log(_EXPERT_TOL) / _EXPERT_MAX_ITER)
        raise ValueError(
            f"env.expert_discount: {gamma!r} means an effective horizon 1/(1-gamma) = "
            f"{1 / (1 - gamma):.3g} steps, and the expert's value iteration would need ~{needed:.3g} "
            f"sweeps (limit {_EXPERT_MAX_ITER}); use at most {math.floor(top * 1e4) / 1e4} "
            "(horizon ~3600; paper: 0.95)"
        )


def model_from_weights(
    reward: Sequence[float], edge: Sequence[float] = (), *, method: str = "weights"
) -> LearnedModel:
    """A linear :class:`LearnedModel` with given ``theta`` (K,) and ``lambda`` (L,).

    An empty ``edge`` means no structure term (MaxEnt-like planning).

    Raises:
        ValueError: for an empty or non-finite ``reward`` or a non-finite ``edge``.
    """
    theta = torch.as_tensor(np.asarray(reward, dtype=np.float64))
    lam = torch.as_tensor(np.asarray(edge, dtype=np.float64))
    if theta.dim() != 1 or len(theta) == 0 or not bool(torch.isfinite(theta).all()):
        raise ValueError(f"reward weights: expected a non-empty finite vector, got {list(reward)}")
    if lam.dim() != 1 or not bool(torch.isfinite(lam).all()):
        raise ValueError(f"edge weights: expected a finite vector, got {list(edge)}")
    edge_model = LinearEdgeWeights(len(lam), init=lam) if len(lam) else None
    return LearnedModel(LinearReward(len(theta), init=theta), edge_model, method)


# ---------------------------------------------------------------------------- training
def train_gridworld(
    *,
    train_map: str | Path = "train",
    method: str = "sal",
    l2: float = 1e-2,
    fixed_goal_weight: float | None = 1.0,
    policy_set: str = "one_state",
    learning_discount: float = 0.95,
    learning_horizon: int | None = None,
    mu0_scale: str | float = "states",
    learning_start: str = "uniform",
    slip: float = 0.05,
    expert_discount: float = 0.95,
    true_weights: Sequence[float] = gw.TRUE_WEIGHTS,
    max_iter: int = 200,
    tol_grad: float = 1e-7,
    tol_change: float = 1e-12,
    check_separable: bool = True,
    seed: int = 0,
    writer: Any = None,
    progress: bool = True,
    reward_model: Any = None,
    edge_model: Any = None,
    restarts: int = 1,
) -> tuple[LearnedModel, dict[str, Any]]:
    """Learns reward (and edge) weights from the expert of one gridworld map (paper sec. 4.1).

    Args:
        train_map: a shipped map name or an ASCII map path (paper: Fig. 2(a), ``"train"``).
        method: ``sal``, ``maxent``, ``amn``, ``logreg`` (Table 1) or ``mce_irl``.
        l2: prior strength.
        fixed_goal_weight: pins ``theta_1`` (goal) to this value; ``None`` learns it.
        policy_set: likelihood normaliser (``one_state``: the paper's); ignored by ``mce_irl``.
        learning_discount: ``gamma`` of the training MDP (paper: 0.95).
        learning_horizon: ``None`` (discounted) or a finite learning horizon.
        mu0_scale: ``"states"`` (``mu0 = 1`` per start state, the paper's) or a total mass.
        learning_start: training start states, ``"uniform"`` or ``"free"``.
        slip, expert_discount, true_weights: dynamics and expert (paper: 0.05, 0.95, (1, -20)).
        max_iter, tol_grad, tol_change: L-BFGS stopping rules.
        check_separable: run the separability LP (not for ``mce_irl``).
        seed: seeds the ``sampled`` policy set.
        writer: optional SummaryWriter, ``train/*`` tags are written by the learner.
        progress: tqdm progress bar.
        reward_model, edge_model: an ``nn.Module`` or a config entry ``{"_target_": path,
            **args}`` (built with ``in_features``, ``width`` = the map's width and
            ``num_actions`` = 4 offered to the constructor; :mod:`salnet.experiments.modules`);
            a reward module needs ``fixed_goal_weight=None``.
        restarts: seeded restarts of a module not affine in its parameters.

    Returns:
        ``(model, metrics)``; ``metrics`` is JSON-friendly: method, map, reward_weights,
        edge_weights, objective, iterations, grad_norm, train_seconds (the optimiser's),
        wall_seconds (expert + separability check + fit), converged, stop_reason, separable.

    Raises:
        ValueError: for an unknown method or invalid learner settings.
    """
    check_choice("method", method, LEARNERS)
    layout = resolve_map(train_map)
    mdp = gw.make_gridworld_mdp(
        layout,
        discount=learning_discount,
        slip=slip,
        initial_scale=_mu0_scale(mu0_scale),
        start=learning_start,
        horizon=learning_horizon,
    )
    expert = gw.expert_policy(
        layout, discount=expert_discount, slip=slip, true_weights=true_weights
    )
    demo = Demonstration.full(mdp, expert)
    fixed = None if fixed_goal_weight is None else {0: float(fixed_goal_weight)}
    modules = _modules(
        reward_model,
        edge_model,
        restarts,
        reward_context={
            "in_features": mdp.num_features,
            "width": layout.width,
            "num_actions": mdp.num_actions,
        },
        edge_context={"in_features": mdp.num_edge_features},
    )
    if "reward_model" in modules and fixed is not None:
        raise ValueError(
            f"env.fixed_goal_weight={fixed_goal_weight!r} pins the goal weight of the linear "
            "reward; a reward module has none: set env.fixed_goal_weight=null"
        )
    start_time = time.perf_counter()
    model = learn(
        mdp,
        demo,
        method=method,
        l2=l2,
        fixed_reward=fixed,
        **modules,
        **(
            {}
            if method == "mce_irl"
            else {"policy_set": policy_set, "seed": seed, "check_separable": check_separable}
        ),
        max_iter=max_iter,
        tol_grad=tol_grad,
        tol_change=tol_change,
        writer=writer,
        progress=progress,
    )
    wall = time.perf_counter() - start_time
    summary = model.summary()
    metrics: dict[str, Any] = {
        "method": method,
        "map": str(train_map),
        "reward_weights": summary.get("reward_weights"),
        "edge_weights": summary.get("edge_weights"),
        "objective": summary.get("objective"),
        "iterations": summary.get("iterations"),
        "grad_norm": summary.get("grad_norm"),
        "train_seconds": summary.get("train_seconds"),
        "wall_seconds": wall,
        "converged": summary.get("converged"),
        "stop_reason": summary.get("stop_reason"),
        "separable": summary.get("separable"),
    }
    if model.selection is not None:
        metrics["selection"] = {k: v for k, v in model.selection.items() if k != "candidates"}
    logger.info("trained %s on %s: %s", method, layout.name, metrics)
    return model, metrics


def _modules(reward_model, edge_model, restarts, *, reward_context, edge_context) -> dict:
    """``learn`` keywords for modules given as ``nn.Module`` s or config entries."""
    from torch import nn

    from salnet.learning.modules import build_module

    out: dict[str, Any] = {"restarts": restarts}
    for key, spec, context in (
        ("reward_model", reward_model, reward_context),
        ("edge_model", edge_model, edge_context),
    ):
        if isinstance(spec, nn.Module):
            out[key] = spec
        elif spec is not None and spec.get("_target_") is not None:
            out[key] = build_module(f"method.{key}", dict(spec), **context)
    return out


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
    """The learned model's planned first-step policy on the noise-free training map.

    Returns:
        ``(layout, policy (S,), expert (S,), agreement)``, ``agreement`` the fraction of states
        where ``policy[0]`` of Algorithm 2 equals the expert's action.
    """
    layout = resolve_map(train_map)
    mdp = gw.make_gridworld_mdp(layout, slip=slip, start="free")
    plan = plan_with_model(model, mdp, _planner(planner), plan_horizon)
    policy = plan.policy[0].cpu().numpy()
    expert = gw.expert_policy(
        layout, discount=expert_discount, slip=slip, true_weights=true_weights
    )
    return layout, policy, expert, float(np.mean(policy == expert))


def _planner(
    planner: str | Planner, options: Mapping[str, Any] | None = None, discount: float | None = 1.0
) -> Planner:
    if isinstance(planner, Planner):
        return planner
    return make_planner(planner, discount=discount, **dict(options or {}))


def plan_with_model(model: LearnedModel, mdp, planner: Planner, horizon: int):
    """:func:`salnet.planning.plan_with_model` over ``horizon`` steps (the one rule for
    negative edge weights: clipped to 0 with a warning; the planner scores with the model's
    own ``mu0``, which on the gridworld is the maps' ``mu0 = 1`` per state)."""
    return _plan_with_model(model, mdp, planner, horizon=horizon)


# ---------------------------------------------------------------------------- evaluation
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
        records: one JSON-friendly dict per (map, noise level), see the module docstring.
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
    (module docstring), exactly as :func:`evaluate_gridworld` draws it."""
    key = [int(seed), zlib.crc32(map_label.encode()), round(noise * 1e6), int(draw)]
    rng = np.random.default_rng(key)
    phi2 = gw.add_noise(
        layout, noise, rng, amplitude=noise_amplitude, mode=noise_mode, pool=noise_pool
    )
    mdp = gw.make_gridworld_mdp(layout, phi2=phi2, slip=slip, start=start)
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


def evaluate_gridworld(
    model: LearnedModel | tuple[Sequence[float], Sequence[float]],
    *,
    maps: Sequence[str | Path] = ("test1", "test2"),
    noise_levels: Sequence[float] = tuple(round(0.1 * k, 1) for k in range(11)),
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
        seed: common random numbers (module docstring).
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
    pl = _planner(planner, planner_options, plan_discount)
    per_draw = num_trials // noise_draws
    figure_levels = {round(float(p), 9) for p in figure_noise_levels}
    out = GridworldEvaluation()
    bar = tqdm(
        total=len(maps) * len(levels) * noise_draws,
        desc=f"eval {label}",
        disable=not progress,
        leave=False,
    )
    for map_ref in maps:
        layout = resolve_map(map_ref)
        name = _map_label(layout, map_ref)
        for p in levels:
            scores = []
            for d in range(noise_draws):
                nd = noise_draw(
                    layout,
                    map_label=name,
                    noise=p,
                    draw=d,
                    seed=seed,
                    noise_amplitude=noise_amplitude,
                    noise_mode=noise_mode,
                    noise_pool=noise_pool,
                    start=start,
                    slip=slip,
                    true_weights=true_weights,
                )
                sc = score_on_draw(
                    model,
                    nd,
                    planner=pl,
                    plan_horizon=plan_horizon,
                    trial_length=trial_length,
                    num_trials=per_draw,
                )
                scores.append(sc)
                if d == 0 and round(p, 9) in figure_levels:
                    out.snapshots.append(
                        PolicySnapshot(name, p, nd.phi2, layout.goal.copy(), sc.first_policy)
                    )
                bar.update(1)
            rec = draw_record(scores, method=label, map_label=name, noise=p)
            out.records.append(rec)
            logger.info(
                "%s %s noise %.0f%%: %.4f +- %.4f (exact %.4f)",
                label,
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
    bar.close()
    return out


def draw_record(
    scores: Sequence[DrawScore], *, method: str, map_label: str, noise: float
) -> dict[str, Any]:
    """The JSON record of one (map, level) from its per-draw scores (module docstring)."""
    pooled = np.concatenate([s.returns for s in scores])
    means = np.asarray([s.mean for s in scores])
    exacts = np.asarray([s.exact for s in scores])
    return {
        "method": method,
        "map": map_label,
        "noise": float(noise),
        "mean": float(pooled.mean()),
        "stderr": float(pooled.std(ddof=1) / math.sqrt(len(pooled)))
        if len(pooled) > 1
        else float("nan"),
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
    """Start-up checks of the Fig. 2 protocol (every map resolves; sizes and levels valid).

    Raises:
        ValueError: naming the setting (with ``prefix``, e.g. ``env.eval.``).
    """
    levels = [float(p) for p in noise_levels]
    if not levels or any(not 0.0 <= p <= 1.0 for p in levels):
        raise ValueError(f"{prefix}noise_levels: expected a non-empty list in [0, 1], got {levels}")
    if not maps:
        raise ValueError(f"{prefix}maps: expected at least one test map")
    for m in maps:
        check_map(f"{prefix}maps", m)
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


# ---------------------------------------------------------------------------- figures
def error_bar(rec: Mapping[str, Any]) -> float:
    """The error bar plotted for a record: ``stderr_draws`` when defined, else ``stderr``."""
    se = rec.get("stderr_draws")
    return float(rec["stderr"]) if se is None or not math.isfinite(se) else float(se)


def noise_curve_figure(
    records: Sequence[Mapping[str, Any]], *, title: str | None = None, value: str = "mean"
) -> Figure:
    """Fig. 2(e, f): average true reward versus the percentage of noisy states.

    One axes per map, one line per method, error bars from :func:`error_bar` (between-draw
    standard error when there are several draws, else the pooled Monte Carlo one).

    Args:
        records: evaluation records (any number of methods and maps).
        value: ``"mean"`` (Monte Carlo) or ``"exact"``.
    """
    from matplotlib.figure import Figure

    maps = list(dict.fromkeys(r["map"] for r in records))
    methods = list(dict.fromkeys(r["method"] for r in records))
    fig = Figure(figsize=(5.0 * len(maps), 3.8), layout="constrained")
    axes = fig.subplots(1, len(maps), squeeze=False)[0]
    for ax, m in zip(axes, maps):
        for meth in methods:
            rows = sorted(
                (r for r in records if r["map"] == m and r["method"] == meth),
                key=lambda r: r["noise"],
            )
            if not rows:
                continue
            x = [100 * r["noise"] for r in rows]
            y = [r[value] for r in rows]
            err = [
                error_bar(r) if value == "mean" else (r.get("exact_stderr_draws") or 0.0)
                for r in rows
            ]
            err = [0.0 if not math.isfinite(e) else e for e in err]
            ax.errorbar(x, y, yerr=err, marker="o", capsize=3, label=meth)
        ax.set_xlabel("noisy states (%)")
        ax.set_ylabel("average true reward (50 steps, $\\gamma=1$)")
        ax.set_title(m if title is None else f"{title}: {m}")
        ax.grid(alpha=0.3)
        ax.legend()
    return fig


def snapshot_figure(snap: PolicySnapshot, *, method: str) -> Figure:
    """Policy arrows over the noisy ``phi2`` of one snapshot (Fig. 2(b-d) style)."""
    return gw.policy_arrows_figure(
        snap.phi2,
        snap.policy,
        goal=snap.goal,
        title=f"{method} on {snap.map}, {100 * snap.noise:.0f}% noisy states",
    )


# ---------------------------------------------------------------------------- plug-in
@dataclass
class GridworldEvalConfig:
    """The Fig. 2(e, f) protocol (``env.eval``; keywords of :func:`evaluate_gridworld`).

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


@dataclass
class GridworldConfig:
    """The 10 x 25 slippery gridworld of sec. 4.1 (``env=gridworld``; keywords of
    :func:`train_gridworld`).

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


class GridworldEnv(ExperimentEnv):
    """The gridworld plug-in: learns from the expert of ``train_map``, evaluates Fig. 2."""

    name = "gridworld"
    Config = GridworldConfig
    num_features = 2
    module_options = True

    def _train_settings(self) -> dict[str, Any]:
        return {k: v for k, v in asdict(self.config).items() if k not in ("name", "eval")}

    def noise_model(self) -> GridworldNoise:
        """The Fig. 2 noise of ``env.eval`` (amplitude, mode, pool) at ``env.eval.robust_levels``:
        what ``planner=robust`` validates on."""
        e = self.config.eval
        return GridworldNoise(
            amplitude=e.noise_amplitude,
            mode=e.noise_mode,
            pool=e.noise_pool,
            levels=tuple(e.robust_levels),
        )

    def train_mdp(self):
        """The clean training MDP as :func:`train_gridworld` builds it."""
        c = self.config
        return gw.make_gridworld_mdp(
            resolve_map(c.train_map),
            discount=c.learning_discount,
            slip=c.slip,
            initial_scale=_mu0_scale(c.mu0_scale),
            start=c.learning_start,
            horizon=c.learning_horizon,
        )

    def fitted_planner(self, planner: Any, model: Any, *, seed: int, writer: Any = None) -> Any:
        """``planner`` itself, or for ``planner=robust`` a copy fitted to ``model`` on noised
        copies of the training map (cached per model: train and evaluate fit once)."""
        if not getattr(planner, "needs_noise_model", False):
            return planner
        cache = self.__dict__.setdefault("_fitted", {})
        key = (id(model), id(planner), int(seed))
        if key not in cache:
            fitted = planner.fitted_copy(
                model,
                self.train_mdp(),
                self.noise_model(),
                seed=seed,
                horizon=self.config.eval.plan_horizon,
            )
            cache[key] = (model, fitted)  # the model is kept so that its id stays unique
            if writer is not None:
                from salnet.planning.robust import validation_figure

                writer.add_figure("plan/robust_validation", validation_figure(fitted.record()))
                choice = fitted.record()["choice"]
                writer.add_scalar("plan/robust_edge_scale", choice["edge_scale"])
                writer.add_scalar("plan/robust_temperature", choice["temperature"])
        return cache[key][1]

    def validate(self, *, method: str | None = None) -> None:
        super().validate(method=method)
        c, e = self.config, self.config.eval
        check_map("env.train_map", c.train_map)
        if len(c.true_weights) != self.num_features:
            raise ValueError(
                f"env.true_weights: needs {self.num_features} entries (goal, bad), "
                f"got {list(c.true_weights)}"
            )
        _mu0_scale(c.mu0_scale)
        check_discount("env.expert_discount", c.expert_discount)
        _check_expert_discount(c.expert_discount)
        check_discount(
            "env.learning_discount", c.learning_discount, allow_one=c.learning_horizon is not None
        )
        if c.learning_horizon is not None:
            check_positive_int("env.learning_horizon", c.learning_horizon)
        if not 0.0 <= c.slip <= 1.0:
            raise ValueError(f"env.slip: expected a probability in [0, 1], got {c.slip!r}")
        check_choice("env.learning_start", c.learning_start, ("uniform", "free"))
        check_gridworld_eval(
            maps=e.maps,
            noise_levels=e.noise_levels,
            noise_draws=e.noise_draws,
            num_trials=e.num_trials,
            trial_length=e.trial_length,
            plan_horizon=e.plan_horizon,
            prefix="env.eval.",
        )
        if not (math.isfinite(e.noise_amplitude) and e.noise_amplitude >= 0):
            raise ValueError(
                f"env.eval.noise_amplitude: expected a finite number >= 0 (paper: 0.2), "
                f"got {e.noise_amplitude!r}"
            )
        self.noise_model()  # robust_levels and the noise settings, checked once
        bad = [p for p in e.figure_noise_levels if not 0.0 <= float(p) <= 1.0]
        if bad:
            raise ValueError(f"env.eval.figure_noise_levels: expected levels in [0, 1], got {bad}")
        check_choice("env.eval.noise_mode", e.noise_mode, ("uniform", "additive"))
        check_choice("env.eval.noise_pool", e.noise_pool, ("free", "all"))
        check_choice("env.eval.start", e.start, ("free", "uniform"))

    def train(self, *, method, trainer, planner, seed, out_dir, writer=None):
        t = trainer
        model, metrics = train_gridworld(
            **self._train_settings(),
            method=method.name,
            l2=method.l2,
            policy_set=method.policy_set,
            max_iter=t.max_iter,
            tol_grad=t.tol_grad,
            tol_change=t.tol_change,
            check_separable=t.check_separable,
            seed=seed,
            writer=writer,
            progress=t.progress,
            reward_model=dict(method.reward_model),
            edge_model=dict(method.edge_model),
            restarts=method.restarts,
        )
        c = self.config
        planner = self.fitted_planner(planner, model, seed=seed, writer=writer)
        if getattr(planner, "needs_noise_model", False):
            metrics["robust"] = planner.record()
        layout, policy, expert, agreement = training_policy(
            model,
            train_map=c.train_map,
            planner=planner,
            plan_horizon=c.eval.plan_horizon,
            slip=c.slip,
            expert_discount=c.expert_discount,
            true_weights=c.true_weights,
        )
        metrics["train_expert_agreement"] = agreement
        if writer is not None:
            fig = gw.policy_arrows_figure(
                layout, policy, title=f"{method.name} on {c.train_map} (agreement {agreement:.2f})"
            )
            writer.add_figure("train/policy", fig)
            writer.add_figure(
                "train/expert", gw.policy_arrows_figure(layout, expert, title="expert")
            )
            writer.add_hparams(
                {
                    "method": method.name,
                    "l2": method.l2,
                    "policy_set": method.policy_set,
                    "fixed_goal_weight": str(c.fixed_goal_weight),
                    "learning_discount": c.learning_discount,
                    "seed": seed,
                },
                {
                    "hparam/objective": metrics["objective"] or 0.0,
                    "hparam/train_expert_agreement": agreement,
                },
                run_name=".",
            )
        return model, metrics

    def untrained_models(self, weights) -> dict[str, Any]:
        if weights.reward is None:
            raise ValueError(
                "env=gridworld: give checkpoint=PATH (a train.py checkpoint.pt) or "
                "weights (weights=sal_paper, or weights.reward=[1.2,-18.0] "
                "weights.edge=[0.28])"
            )
        if len(weights.reward) != self.num_features:
            raise ValueError(
                f"weights.reward: needs {self.num_features} entries (goal, bad), "
                f"got {len(weights.reward)}: {list(weights.reward)}"
            )
        if len(weights.edge) > 1:
            raise ValueError(
                f"weights.edge: needs 0 or 1 entries (one constant edge feature), "
                f"got {len(weights.edge)}: {list(weights.edge)}"
            )
        return {
            weights.method: model_from_weights(weights.reward, weights.edge, method=weights.method)
        }

    def evaluate(self, models, *, planner, seed, out_dir, writer=None, progress=True):
        out = Path(out_dir)
        settings = asdict(self.config.eval)
        robust_levels = settings.pop("robust_levels")
        records, summaries, robust = [], {}, {}
        for label, model in models.items():
            model_planner = self.fitted_planner(planner, model, seed=seed, writer=writer)
            if model_planner is not planner:
                robust[label] = model_planner.record()
            res = evaluate_gridworld(
                model,
                **settings,
                planner=model_planner,
                slip=self.config.slip,
                true_weights=self.config.true_weights,
                method=label,
                seed=seed,
                writer=writer,
                progress=progress,
            )
            records += res.records
            summaries[label] = model.summary()
            for snap in res.snapshots:
                fig = snapshot_figure(snap, method=label)
                # labels and map names may come from a checkpoint: data, never a path
                where = f"{safe_name(snap.map)}_{round(100 * snap.noise)}"
                name = (
                    f"policy_{safe_name(label)}_{where}" if len(models) > 1 else f"policy_{where}"
                )
                save_figure(fig, out / f"{name}.png", dpi=100)
                if writer is not None:
                    writer.add_figure(f"eval/{snap.map}/policy", fig, round(100 * snap.noise))
        payload = {
            "method": next(iter(models)) if len(models) == 1 else sorted(models),
            "weights": summaries[next(iter(models))] if len(models) == 1 else summaries,
            "stderr_note": "stderr: pooled SE over all trials; stderr_draws: SE over noise draws",
            # what compare checks before it puts runs side by side (same draws, same rules)
            "protocol": {
                **settings,
                "slip": self.config.slip,
                "true_weights": list(self.config.true_weights),
                "seed": seed,
                "planner_discount": getattr(planner, "discount", None),
                **_protocol_of(planner, robust_levels if robust else None),
            },
            "records": records,
        }
        if robust:  # planner=robust: its choice and validation table per model
            payload["robust"] = robust if len(models) > 1 else robust[next(iter(models))]
        write_json(out / "results.json", payload)
        from salnet.experiments.compare import write_csv

        write_csv(out / "results.csv", records)
        curve = noise_curve_figure(records, title=None if len(models) > 1 else next(iter(models)))
        save_figure(curve, out / "noise_curve.png", dpi=120)
        if writer is not None:
            writer.add_figure("eval/noise_curve", curve)
        summary: dict[str, Any] = {
            "eval_mean": {f"{r['method']}/{r['map']}@{r['noise']:g}": r["mean"] for r in records}
        }
        if robust:
            summary["robust_choice"] = {k: v["choice"] for k, v in robust.items()}
        return summary


def _protocol_of(planner: Any, robust_levels: Sequence[float] | None) -> dict[str, Any]:
    """:func:`planner_protocol`, with ``planner=robust``'s validation levels among its options
    (a planner key: ``compare --compare-planners`` puts such rows beside the others)."""
    out = planner_protocol(planner)
    if robust_levels is not None:
        out["planner_options"] = {**out["planner_options"], "robust_levels": list(robust_levels)}
    return out


register_env(GridworldEnv)
