"""The gridworld experiment of Boularias, Kroemer & Peters (2012), section 4.1 and Fig. 2.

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
   (:func:`~salnet.evaluation.rollout.exact_expected_return`).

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
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from tqdm.auto import tqdm

from salnet.envs import gridworld as gw
from salnet.evaluation.rollout import exact_expected_return, simulate
from salnet.learning import Demonstration, LearnedModel, learn
from salnet.learning.sal import METHODS
from salnet.model.kernels import LinearEdgeWeights, LinearReward
from salnet.planning.planners import PLANNERS, make_planner

if TYPE_CHECKING:
    from matplotlib.figure import Figure

logger = logging.getLogger(__name__)

__all__ = [
    "ALL_METHODS",
    "GridworldEvaluation",
    "PolicySnapshot",
    "error_bar",
    "evaluate_gridworld",
    "model_from_weights",
    "noise_curve_figure",
    "resolve_map",
    "snapshot_figure",
    "train_gridworld",
    "training_policy",
]

ALL_METHODS: tuple[str, ...] = (*METHODS, "mce_irl")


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
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"mu0_scale: expected 'states' or a positive number, got {value!r}")
    return float(value)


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
    map_name: str | Path = "train",
    method: str = "sal",
    l2: float = 1e-2,
    fixed_goal_weight: float | None = 1.0,
    policy_set: str = "one_state",
    learning_discount: float = 0.95,
    horizon: int | None = None,
    mu0_scale: str | float = "states",
    start: str = "uniform",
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
) -> tuple[LearnedModel, dict[str, Any]]:
    """Learns reward (and edge) weights from the expert of one gridworld map (paper sec. 4.1).

    Args:
        map_name: a shipped map name or an ASCII map path (paper: Fig. 2(a), ``"train"``).
        method: ``sal``, ``maxent``, ``amn``, ``logreg`` (Table 1) or ``mce_irl``.
        l2: prior strength.
        fixed_goal_weight: pins ``theta_1`` (goal) to this value; ``None`` learns it.
        policy_set: likelihood normaliser (``one_state``: the paper's); ignored by ``mce_irl``.
        learning_discount: ``gamma`` of the training MDP (paper: 0.95).
        horizon: ``None`` (discounted) or a finite learning horizon.
        mu0_scale: ``"states"`` (``mu0 = 1`` per start state, the paper's) or a total mass.
        start: training start states, ``"uniform"`` or ``"free"``.
        slip, expert_discount, true_weights: dynamics and expert (paper: 0.05, 0.95, (1, -20)).
        max_iter, tol_grad, tol_change: L-BFGS stopping rules.
        check_separable: run the separability LP (not for ``mce_irl``).
        seed: seeds the ``sampled`` policy set.
        writer: optional SummaryWriter, ``train/*`` tags are written by the learner.
        progress: tqdm progress bar.

    Returns:
        ``(model, metrics)``; ``metrics`` is JSON-friendly: method, map, reward_weights,
        edge_weights, objective, iterations, grad_norm, train_seconds (the optimiser's),
        wall_seconds (expert + separability check + fit), converged, stop_reason, separable.

    Raises:
        ValueError: for an unknown method or invalid learner settings.
        ModuleNotFoundError: for ``mce_irl`` when :mod:`salnet.learning.mce_irl` is absent.
    """
    if method not in ALL_METHODS:
        raise ValueError(f"method: expected one of {list(ALL_METHODS)}, got {method!r}")
    layout = resolve_map(map_name)
    mdp = gw.make_gridworld_mdp(
        layout,
        discount=learning_discount,
        slip=slip,
        initial_scale=_mu0_scale(mu0_scale),
        start=start,
        horizon=horizon,
    )
    expert = gw.expert_policy(
        layout, discount=expert_discount, slip=slip, true_weights=true_weights
    )
    demo = Demonstration.full(mdp, expert)
    fixed = None if fixed_goal_weight is None else {0: float(fixed_goal_weight)}
    start_time = time.perf_counter()
    if method == "mce_irl":
        try:
            from salnet.learning.mce_irl import learn_mce_irl
        except ModuleNotFoundError as exc:  # the module is developed separately
            raise ModuleNotFoundError(
                f"method 'mce_irl' needs salnet.learning.mce_irl, which is not installed ({exc})"
            ) from exc
        model = learn_mce_irl(
            mdp, demo, l2=l2, fixed_reward=fixed, max_iter=max_iter, tol_grad=tol_grad,
            tol_change=tol_change, writer=writer, progress=progress,
        )
    else:
        model = learn(
            mdp, demo, method=method, l2=l2, fixed_reward=fixed, policy_set=policy_set,
            max_iter=max_iter, tol_grad=tol_grad, tol_change=tol_change,
            check_separable=check_separable, seed=seed, writer=writer, progress=progress,
        )
    wall = time.perf_counter() - start_time
    summary = model.summary()
    metrics: dict[str, Any] = {
        "method": method,
        "map": str(map_name),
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
    logger.info("trained %s on %s: %s", method, layout.name, metrics)
    return model, metrics


def training_policy(
    model: LearnedModel,
    *,
    map_name: str | Path = "train",
    planner: str = "alpha_expansion",
    planner_options: Mapping[str, Any] | None = None,
    plan_horizon: int = 50,
    plan_discount: float | None = 1.0,
    slip: float = 0.05,
    expert_discount: float = 0.95,
    true_weights: Sequence[float] = gw.TRUE_WEIGHTS,
) -> tuple[gw.GridLayout, np.ndarray, np.ndarray, float]:
    """The learned model's planned first-step policy on the noise-free training map.

    Returns:
        ``(layout, policy (S,), expert (S,), agreement)``, ``agreement`` the fraction of states
        where ``policy[0]`` of Algorithm 2 equals the expert's action.
    """
    layout = resolve_map(map_name)
    mdp = gw.make_gridworld_mdp(layout, slip=slip, start="free")
    plan = _plan(model, mdp, planner, planner_options, plan_horizon, plan_discount)
    policy = plan.policy[0].cpu().numpy()
    expert = gw.expert_policy(
        layout, discount=expert_discount, slip=slip, true_weights=true_weights
    )
    return layout, policy, expert, float(np.mean(policy == expert))


def _plan(model, mdp, planner, planner_options, plan_horizon, plan_discount):
    """Algorithm 2 with the model's reward and edge weights; negative edge weights (a learned
    preference for *disagreeing* neighbours, outside the Potts model the planners solve) are
    clipped to 0 with a warning."""
    pl = make_planner(planner, discount=plan_discount, **dict(planner_options or {}))
    with torch.no_grad():
        reward = model.reward_of(mdp).detach()
        edge_w = model.edge_weights_of(mdp).detach()
    if bool((edge_w < 0).any()):
        logger.warning(
            "%s: negative edge weights (min %.3g) clipped to 0 for planning: the Potts planners "
            "need w >= 0", model.method, float(edge_w.min()),
        )
        edge_w = edge_w.clamp(min=0.0)
    return pl.plan(mdp, reward, edge_w, plan_horizon)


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


def _draw_key(seed: int, map_label: str, noise: float, draw: int) -> list[int]:
    return [int(seed), zlib.crc32(map_label.encode()), round(noise * 1e6), int(draw)]


def _se(x: np.ndarray) -> float:
    return float(np.std(x, ddof=1) / math.sqrt(len(x))) if len(x) > 1 else float("nan")


def evaluate_gridworld(
    model: LearnedModel | tuple[Sequence[float], Sequence[float]],
    *,
    maps: Sequence[str | Path] = ("test1", "test2"),
    noise_levels: Sequence[float] = tuple(round(0.1 * k, 1) for k in range(11)),
    noise_draws: int = 10,
    amplitude: float = 0.2,
    mode: str = "uniform",
    pool: str = "free",
    planner: str = "alpha_expansion",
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
        amplitude, mode, pool: see :func:`~salnet.envs.gridworld.add_noise`.
        planner, planner_options: :func:`~salnet.planning.planners.make_planner` name and kwargs.
        plan_horizon: H of Algorithm 2 (paper: 50).
        plan_discount: planning ``gamma`` (paper: 1).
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
    levels = [float(p) for p in noise_levels]
    if not levels or any(not 0.0 <= p <= 1.0 for p in levels):
        raise ValueError(f"noise_levels: expected a non-empty list in [0, 1], got {levels}")
    if not maps:
        raise ValueError("maps: expected at least one test map")
    if noise_draws < 1:
        raise ValueError(f"noise_draws: expected >= 1, got {noise_draws}")
    if num_trials < noise_draws:
        raise ValueError(
            f"num_trials: expected at least one trial per draw, got {num_trials} trials for "
            f"{noise_draws} draws"
        )
    if not 1 <= trial_length <= plan_horizon:
        raise ValueError(
            f"trial_length: expected 1 <= trial_length <= plan_horizon ({plan_horizon}), got "
            f"{trial_length}"
        )
    if planner not in PLANNERS:
        raise ValueError(f"planner: expected one of {sorted(PLANNERS)}, got {planner!r}")
    per_draw = num_trials // noise_draws
    figure_levels = {round(float(p), 9) for p in figure_noise_levels}
    out = GridworldEvaluation()
    bar = tqdm(total=len(maps) * len(levels) * noise_draws, desc=f"eval {label}",
               disable=not progress, leave=False)
    for map_ref in maps:
        layout = resolve_map(map_ref)
        name = _map_label(layout, map_ref)
        for p in levels:
            means, exacts, plan_secs, returns = [], [], [], []
            min_edge_weight = float("inf")
            for d in range(noise_draws):
                key = _draw_key(seed, name, p, d)
                rng = np.random.default_rng(key)
                phi2 = gw.add_noise(layout, p, rng, amplitude=amplitude, mode=mode, pool=pool)
                mdp = gw.make_gridworld_mdp(layout, phi2=phi2, slip=slip, start=start)
                plan = _plan(model, mdp, planner, planner_options, plan_horizon, plan_discount)
                if mdp.num_edges:
                    with torch.no_grad():
                        min_edge_weight = min(min_edge_weight,
                                              float(model.edge_weights_of(mdp).min()))
                policy = plan.policy[:trial_length]
                r_true = gw.true_reward(layout, mdp, true_weights=true_weights)
                gen = torch.Generator().manual_seed(
                    int(np.random.SeedSequence(key).generate_state(1, np.uint64)[0] >> 1)
                )
                sim = simulate(mdp, policy, r_true, num_trials=per_draw, generator=gen)
                exact = exact_expected_return(mdp, policy, r_true)
                means.append(sim.mean)
                exacts.append(exact)
                plan_secs.append(plan.seconds)
                returns.append(sim.returns.cpu().numpy())
                if d == 0 and round(p, 9) in figure_levels:
                    out.snapshots.append(PolicySnapshot(
                        name, p, phi2, layout.goal.copy(), plan.policy[0].cpu().numpy()))
                bar.update(1)
            pooled = np.concatenate(returns)
            rec = {
                "method": label,
                "map": name,
                "noise": p,
                "mean": float(pooled.mean()),
                "stderr": float(pooled.std(ddof=1) / math.sqrt(len(pooled))) if len(pooled) > 1
                else float("nan"),
                "stderr_draws": _se(np.asarray(means)),
                "exact": float(np.mean(exacts)),
                "exact_stderr_draws": _se(np.asarray(exacts)),
                "plan_seconds": float(np.mean(plan_secs)),
                "num_trials": len(pooled),
                "noise_draws": noise_draws,
                # negative learned edge weights are planned as 0 (Potts planners need w >= 0)
                "edge_weights_clipped": bool(min_edge_weight < 0),
                # per-draw Monte Carlo means, for paired comparisons across methods (common
                # random numbers: draw d is the same noise map and trials for every method)
                "draw_means": [float(x) for x in means],
            }
            out.records.append(rec)
            logger.info("%s %s noise %.0f%%: %.4f +- %.4f (exact %.4f)", label, name,
                        100 * p, rec["mean"], rec["stderr"], rec["exact"])
            if writer is not None:
                step = round(100 * p)
                writer.add_scalar(f"eval/{name}/mean", rec["mean"], step)
                writer.add_scalar(f"eval/{name}/exact", rec["exact"], step)
                writer.add_scalar(f"eval/{name}/stderr", rec["stderr"], step)
                writer.add_scalar(f"plan/{name}/seconds", rec["plan_seconds"], step)
                writer.add_scalar("plan/seconds", rec["plan_seconds"], step)
    bar.close()
    return out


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
            rows = sorted((r for r in records if r["map"] == m and r["method"] == meth),
                          key=lambda r: r["noise"])
            if not rows:
                continue
            x = [100 * r["noise"] for r in rows]
            y = [r[value] for r in rows]
            err = [error_bar(r) if value == "mean" else (r.get("exact_stderr_draws") or 0.0)
                   for r in rows]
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
        snap.phi2, snap.policy, goal=snap.goal,
        title=f"{method} on {snap.map}, {100 * snap.noise:.0f}% noisy states",
    )
