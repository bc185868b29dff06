"""Plans that survive feature noise: plan-time structure strength and reward temperature chosen
on noised copies of the training task (``planner=robust``, issue 20).

SAL's promise (Boularias, Kroemer & Peters 2012, section 4.1, Fig. 2) is robustness: learned on a
clean map, planned on maps whose reward features are noisy, the edge term keeps the plan smooth
where the per-state reward is corrupted. How strongly to trust the edge term and the reward at
plan time is a choice the learner can make on its *own training task* once the user declares the
noise to expect (a noise model, :mod:`salnet.envs.noise`):

1. Draw ``draws`` noised copies ``M~`` of the training MDP at each level of the noise model, from
   seeds of their own (:func:`validation_key`, never an evaluation seed).
2. For each candidate ``(c, k)`` plan every copy with the base planner (Algorithm 2, ``map``,
   ``greedy``, ...) on the tempered model

       R_k(s, a) = R(phi~_k(s, a)),   phi~_k = phi~ with the features of the group scaled by k,
       w_c(e)    = c * max(w(e), 0),                                                     (R1)

   (for a linear reward, scaling the group's features is scaling its weights: ``k theta_j``).
3. Score each plan by its exact return under the model's own **clean** reward on the training
   MDP (no true reward is used),

       J(c, k) = mean over copies of  sum_s mu0(s) V^{pi_{c,k}}(s),  V under R(phi) (clean),    (R2)

   ``mu0`` the model's learning start (``model.learning_start``) or the MDP's; finite horizon:
   ``V^t = r_pi_t + gamma T_pi_t V^{t+1}``; without a horizon the discounted stationary value.
4. Choose the candidate of the best score among the allowed ones,

       rule="mean":  S(c, k) = J(c, k);
       rule="lcb":   S(c, k) = mean_i g_i - z se(g),  g_i = J_i(c, k) - J_i(0, 1)           (R3)

   (``J_i``: the return on copy ``i``; the paired gain over (0, 1) on the same copies and its
   standard error over the copies, ``z = lcb_z``; ``S(0, 1) = 0``), where with
   ``clean_tolerance = tau`` a candidate is allowed only if on the **clean** training MDP
   (level 0) it loses at most ``tau`` per unit of start mass to (0, 1): ``J0(0, 1) - J0(c, k)
   <= tau sum_s mu0(s)`` ((0, 1) is always allowed; ``tau`` is in reward units, the mean
   return per start state). Ties go to the candidate listed first
   (candidates are ordered by ``c`` then by decreasing ``k``, so (0, 1), SAL's own reward
   planned with lambda = 0, wins ties, then smaller ``c``). ``(0, 1)`` and ``(1, 1)`` (the
   paper's planner) are always candidates, so on validation the choice's score matches or beats
   both (under ``rule="mean"``: its return).

Then every test MDP is planned with the chosen ``(c, k)``; with ``adaptive=True`` (the
default) a test MDP whose estimated noise level (read from its features under the declared noise
model, :meth:`salnet.envs.noise.NoiseModel.estimate_level`) is nearest to 0 among ``{0} +
levels`` is planned with (0, 1) instead, (R4). :meth:`RobustPlanner.record` is the JSON-friendly
account (choice, validation table, noise model, seeds) that runs store.

What it assumes: the declared noise model resembles the test-time noise, and the model's clean
reward ranks plans as the true reward would (it is the model's own objective). It cannot help
where no candidate beats (0, 1) on validation (then it is (0, 1)), and it costs
``len(candidates) * len(levels) * draws`` plans of the training task.
"""

from __future__ import annotations

import copy
import json
import logging
import math
import time
import weakref
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Literal

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import torch

from salnet.model.mdp import StructuredMDP
from salnet.planning.planners import (
    PLANNERS,
    Planner,
    PlanResult,
    StationaryPlanResult,
    make_planner,
)

logger = logging.getLogger(__name__)

__all__ = [
    "DEFAULT_EDGE_SCALES",
    "DEFAULT_TEMPERATURES",
    "VALIDATION_TAG",
    "RobustPlanner",
    "TemperedModel",
    "policy_return",
    "temperature_group",
    "validation_figure",
    "validation_key",
]

#: default plan-time edge scales ``c`` (0 and 1 are always added).
DEFAULT_EDGE_SCALES: tuple[float, ...] = (0.0, 0.1, 0.3, 1.0)
#: default reward temperatures ``k`` of the feature group (1 is always added).
DEFAULT_TEMPERATURES: tuple[float, ...] = (1.0, 0.5, 0.3, 0.15)
#: constant in every validation seed key (:func:`validation_key`); the evaluation keys of the
#: env plug-ins (e.g. ``[seed, crc32(map), round(1e6 p), draw]``) have 4 entries, so a key of 6
#: with a non-zero last entry never equals one (numpy pads shorter entropy with zeros).
VALIDATION_TAG = 0x5A1_0020
SEARCHES = ("auto", "grid", "coordinate")
#: the ``race_z`` the study and bench/bench_robust.py measure (R5).
RACE_Z = 2.0
RULES = ("mean", "lcb")


def validation_key(seed: int, level: float, draw: int) -> list[int]:
    """Entropy of the generator of validation draw ``draw`` at ``level``:
    ``[seed, VALIDATION_TAG, round(1e6 level), draw, VALIDATION_TAG, 1]``."""
    return [int(seed), VALIDATION_TAG, round(float(level) * 1e6), int(draw), VALIDATION_TAG, 1]


# --------------------------------------------------------------------------- the tempered model
def temperature_group(model: Any, num_features: int) -> tuple[int, ...]:
    """Default feature group of the temperature: every reward feature except the pinned
    (fixed) coordinates of a linear reward (e.g. the gridworld's goal weight); all features
    for a reward module without ``fixed_mask``."""
    mask = getattr(getattr(model, "reward", None), "fixed_mask", None)
    if isinstance(mask, torch.Tensor) and mask.shape == (num_features,):
        return tuple(int(j) for j in np.flatnonzero(~mask.cpu().numpy()))
    return tuple(range(num_features))


class TemperedModel:
    """``model`` with the features of ``group`` scaled by ``temperature`` in its reward and its
    (clipped) edge weights scaled by ``edge_scale``: (R1). Plans like the model it wraps
    (``learning_start`` and ``method`` pass through)."""

    def __init__(
        self, model: Any, *, edge_scale: float, temperature: float, group: Sequence[int]
    ) -> None:
        self.model, self.edge_scale, self.temperature = model, float(edge_scale), float(temperature)
        self.group = tuple(int(j) for j in group)
        self.method = getattr(model, "method", "model")
        self.learning_start = getattr(model, "learning_start", None)

    def tempered_mdp(self, mdp: StructuredMDP) -> StructuredMDP:
        """``mdp`` with the group's features scaled by the temperature."""
        if self.temperature == 1.0 or not self.group:
            return mdp
        phi = mdp.features.detach().clone()
        phi[:, list(self.group)] *= self.temperature
        return mdp.with_features(phi)

    def reward_of(self, mdp: StructuredMDP) -> torch.Tensor:
        return self.model.reward_of(self.tempered_mdp(mdp))

    def edge_weights_of(self, mdp: StructuredMDP) -> torch.Tensor:
        w = self.model.edge_weights_of(mdp)
        return self.edge_scale * w.clamp(min=0.0)

    def __repr__(self) -> str:
        return (
            f"TemperedModel({self.method}, edge_scale={self.edge_scale}, "
            f"temperature={self.temperature}, group={list(self.group)})"
        )


# --------------------------------------------------------------------------- exact scoring (R2)
def _pair_table(mdp: StructuredMDP) -> np.ndarray:
    table = np.full((mdp.num_states, mdp.num_actions), -1, dtype=np.int64)
    table[mdp.pair_state.cpu().numpy(), mdp.pair_action.cpu().numpy()] = np.arange(mdp.num_pairs)
    return table


def _trans(mdp: StructuredMDP) -> sp.csr_matrix:
    return sp.csr_matrix(
        (
            mdp.trans_prob.cpu().numpy(),
            (mdp.trans_pair.cpu().numpy(), mdp.trans_next.cpu().numpy()),
        ),
        shape=(mdp.num_pairs, mdp.num_states),
    )


def policy_return(
    mdp: StructuredMDP,
    policy: torch.Tensor | np.ndarray,
    reward: torch.Tensor | np.ndarray,
    *,
    start: torch.Tensor | np.ndarray,
    discount: float,
) -> float:
    """Exact return ``sum_s mu0(s) V^pi(s)`` of a deterministic policy, (R2).

    Args:
        mdp: dynamics (its features are not used).
        policy: (H, S) actions (finite horizon H: ``V^H = 0``, ``V^t = r_{pi_t} + gamma
            T_{pi_t} V^{t+1}``) or (S,) (stationary: ``V = (I - gamma P_pi)^-1 r_pi``, needs
            ``discount < 1``).
        reward: (P,) per-pair reward.
        start: (S,) ``mu0`` (any mass).
        discount: ``gamma``.

    Raises:
        ValueError: for wrong shapes, an invalid action, or a stationary policy with gamma >= 1.
    """
    pol = np.asarray(policy.cpu() if isinstance(policy, torch.Tensor) else policy, dtype=np.int64)
    r = np.asarray(reward.detach().cpu() if isinstance(reward, torch.Tensor) else reward, float)
    mu0 = np.asarray(start.cpu() if isinstance(start, torch.Tensor) else start, float)
    S = mdp.num_states
    if r.shape != (mdp.num_pairs,) or mu0.shape != (S,):
        raise ValueError(
            f"policy_return: reward {r.shape} / start {mu0.shape}, expected "
            f"({mdp.num_pairs},) / ({S},)"
        )
    stationary = pol.ndim == 1
    pol2 = pol[None] if stationary else pol
    if pol2.ndim != 2 or pol2.shape[1] != S:
        raise ValueError(f"policy_return: policy shape {pol.shape}, expected (H, {S}) or ({S},)")
    pairs = _pair_table(mdp)[np.arange(S)[None, :], pol2]
    if (pairs < 0).any():
        raise ValueError("policy_return: the policy plays an invalid action")
    T = _trans(mdp)
    if stationary:
        if not discount < 1.0:
            raise ValueError(f"policy_return: a stationary policy needs gamma < 1, got {discount}")
        p = pairs[0]
        v = spla.spsolve((sp.identity(S, format="csc") - discount * T[p]).tocsc(), r[p])
        return float(mu0 @ np.atleast_1d(v))
    v = np.zeros(S)
    for t in range(pairs.shape[0] - 1, -1, -1):
        q = r + discount * (T @ v)
        v = q[pairs[t]]
    return float(mu0 @ v)


# --------------------------------------------------------------------------- the planner
def _grid(name: str, values: Sequence[float], must: Sequence[float], *, low: float) -> list[float]:
    try:
        vals = [float(v) for v in values]
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a list of numbers, got {values!r}") from None
    bad = [v for v in vals if not (math.isfinite(v) and v >= low)]
    if bad or not vals:
        raise ValueError(
            f"{name}: expected a non-empty list of finite numbers >= {low}, got {vals}"
        )
    return sorted(set(vals) | set(must))


class RobustPlanner(Planner):
    """A base planner whose plan-time edge scale ``c`` and reward temperature ``k`` are chosen
    on noised copies of the training task (module docstring, (R1)-(R2)).

    Use: ``planner = make_planner("robust", base="alpha_expansion", discount=1.0)``, then
    ``planner.fit(model, train_mdp, noise_model, seed=0, horizon=50)``, then plan test MDPs
    through :func:`salnet.planning.plan_with_model` (or :meth:`plan_model`). Unfitted, or
    without a noise model, it refuses to plan.

    Args:
        base: the wrapped planner (a key of :data:`PLANNERS` other than ``robust``).
        edge_scales: candidate ``c >= 0`` (0 and 1 always added).
        temperatures: candidate ``k > 0`` (1 always added).
        draws: noised copies of the training task per noise level.
        temperature_features: feature indices the temperature scales; ``None``:
            :func:`temperature_group` (all but pinned coordinates); ``"noise"``: the features
            the noise model changes (``noise_model.features``).
        search: ``grid`` (every candidate), ``coordinate`` (coordinate ascent from (0, 1):
            best ``k`` at the current ``c``, then best ``c`` at that ``k``, until no change;
            evaluates (0, 1) and (1, 1) first; the first line, ``c = 0``, needs no MRF) or
            ``auto`` (grid up to ``max_grid`` candidates). Default ``coordinate``: on every fit
            of ``python -m salnet.experiments.studies.robust_planning`` it chose what the full
            grid chooses, with 7 of the 12 ``c > 0`` candidates for SAL.
        max_grid: the ``auto`` threshold.
        start: ``model`` (score (R2) and plan under ``model.learning_start`` where it fits the
            MDP) or ``mdp`` (the MDP's ``mu0``).
        base_options: keyword options of the base planner.
        rule: ``mean`` (the best mean validation return) or ``lcb`` (the best lower confidence
            bound ``gain - lcb_z * se`` of the paired gain over (0, 1)), (R3).
        lcb_z: ``z`` of ``rule="lcb"``.
        clean_tolerance: ``None`` (no constraint) or ``tau >= 0``: only candidates losing at
            most ``tau`` per start state (``tau sum mu0``) to (0, 1) on the clean training MDP
            are chosen (one more plan per candidate), (R3).
        race_z: ``None`` (default: every evaluated candidate on every copy) or ``z > 0``:
            racing over the draws (R5). Each line of the search (and the whole grid with
            ``search="grid"``) evaluates its candidates on draw 0 of every level, then adds
            one draw at a time
            to the candidates still in the race, dropping every candidate whose paired
            shortfall to the line's leader (the best mean on the draws all of them have) is
            more than ``z`` standard errors of the paired differences; the leader after the
            last draw, or the last one standing, wins the line. The choice is then the
            search's end point (``coordinate``) or the grid's winner. Only with
            ``rule="mean"``; (1, 1) is not evaluated unless a line reaches it.
        adaptive: ``True`` (default) or ``False`` (plan every test MDP with the choice). With
            ``True``, before planning a test MDP, estimate its noise level from its features
            (``noise_model.estimate_level(mdp, train_mdp)``: the fraction of the pool whose
            noised features take values the clean training task never takes) and, when the
            nearest of ``{0} + levels`` is 0 (ties go to the lower level), plan with (0, 1):
            at level 0 the copies are the clean training task, where (0, 1), backward
            induction on the model's own reward, maximises (R2) over every policy, so no
            structure or temperature is risked where no noise is seen, (R4). Otherwise, or
            where the noise model cannot estimate a level (``None``), the choice. It reads the
            test task's features only (no reward, no seed).
        discount: planning ``gamma`` of the base planner and of (R2); default the MDP's.

    Raises:
        ValueError: for bad options.
    """

    name = "robust"
    needs_noise_model = True

    def __init__(
        self,
        base: str = "alpha_expansion",
        edge_scales: Sequence[float] = DEFAULT_EDGE_SCALES,
        temperatures: Sequence[float] = DEFAULT_TEMPERATURES,
        draws: int = 5,
        temperature_features: Sequence[int] | str | None = None,
        search: str = "coordinate",
        max_grid: int = 64,
        start: str = "model",
        base_options: Mapping[str, Any] | None = None,
        rule: str = "mean",
        lcb_z: float = 2.0,
        clean_tolerance: float | None = None,
        race_z: float | None = None,
        adaptive: bool = True,
        *,
        discount: float | None = None,
    ) -> None:
        super().__init__(discount=discount)
        if base == self.name or base not in PLANNERS:
            raise ValueError(
                f"base: expected one of {sorted(n for n in PLANNERS if n != self.name)}, "
                f"got {base!r}"
            )
        self.base = base
        self.base_planner = make_planner(base, discount=discount, **dict(base_options or {}))
        self.base_options = dict(base_options or {})
        self.edge_scales = _grid("edge_scales", edge_scales, (0.0, 1.0), low=0.0)
        self.temperatures = _grid("temperatures", temperatures, (1.0,), low=1e-12)
        if isinstance(draws, bool) or not isinstance(draws, (int, np.integer)) or draws < 1:
            raise ValueError(f"draws: expected an integer >= 1, got {draws!r}")
        self.draws = int(draws)
        if isinstance(temperature_features, str):
            if temperature_features != "noise":
                raise ValueError(
                    "temperature_features: expected a list of indices, 'noise' or None, got "
                    f"{temperature_features!r}"
                )
            self.temperature_features: list[int] | Literal["noise"] | None = "noise"
        else:
            try:
                self.temperature_features = (
                    None if temperature_features is None else [int(j) for j in temperature_features]
                )
            except (TypeError, ValueError):
                raise ValueError(
                    "temperature_features: expected a list of indices, 'noise' or None, got "
                    f"{temperature_features!r}"
                ) from None
        if search not in SEARCHES:
            raise ValueError(f"search: expected one of {SEARCHES}, got {search!r}")
        self.search = search
        if isinstance(max_grid, bool) or not isinstance(max_grid, int) or max_grid < 1:
            raise ValueError(f"max_grid: expected an integer >= 1, got {max_grid!r}")
        self.max_grid = max_grid
        if start not in ("model", "mdp"):
            raise ValueError(f"start: expected 'model' or 'mdp', got {start!r}")
        self.start = start
        if rule not in RULES:
            raise ValueError(f"rule: expected one of {RULES}, got {rule!r}")
        self.rule = rule
        if isinstance(lcb_z, bool) or not isinstance(lcb_z, (int, float)) or not lcb_z >= 0:
            raise ValueError(f"lcb_z: expected a number >= 0, got {lcb_z!r}")
        self.lcb_z = float(lcb_z)
        if clean_tolerance is not None and (
            isinstance(clean_tolerance, bool)
            or not isinstance(clean_tolerance, (int, float))
            or not (math.isfinite(clean_tolerance) and clean_tolerance >= 0)
        ):
            raise ValueError(
                f"clean_tolerance: expected None or a finite number >= 0, got {clean_tolerance!r}"
            )
        self.clean_tolerance = None if clean_tolerance is None else float(clean_tolerance)
        if race_z is not None and (
            isinstance(race_z, bool)
            or not isinstance(race_z, (int, float))
            or not (race_z > 0 and not math.isnan(race_z))
        ):
            raise ValueError(f"race_z: expected None or a number > 0, got {race_z!r}")
        if race_z is not None and rule != "mean":
            raise ValueError(f"race_z: racing needs rule='mean', got rule={rule!r}")
        self.race_z = None if race_z is None else float(race_z)
        if not isinstance(adaptive, (bool, np.bool_)):
            raise TypeError(f"adaptive: expected True or False, got {adaptive!r}")
        self.adaptive = bool(adaptive)
        self._noise_model: Any = None
        self._reference: StructuredMDP | None = None
        self.choice: tuple[float, float] | None = None
        self._record: dict[str, Any] | None = None
        self._group: tuple[int, ...] = ()
        self._fitted_for: Any = None

    def __repr__(self) -> str:
        state = "unfitted" if self.choice is None else f"choice={self.choice}"
        return f"RobustPlanner(base={self.base!r}, {state}, discount={self.discount})"

    def settings(self) -> dict[str, Any]:
        """What identifies the plans (the choice itself is in :meth:`record`)."""
        return {
            "name": self.name,
            "options": {
                "base": self.base,
                "base_settings": self.base_planner.settings(),
                "edge_scales": list(self.edge_scales),
                "temperatures": list(self.temperatures),
                "draws": self.draws,
                "temperature_features": self.temperature_features,
                "search": self.search,
                "start": self.start,
                "rule": self.rule,
                "lcb_z": self.lcb_z,
                "clean_tolerance": self.clean_tolerance,
                "race_z": self.race_z,
                "adaptive": self.adaptive,
            },
            "discount": self.discount,
        }

    # ---------------------------------------------------------------- candidates
    def candidates(self) -> list[tuple[float, float]]:
        """Every ``(c, k)`` of the grid, in tie-breaking order (``c`` up, ``k`` down)."""
        return [(c, k) for c in self.edge_scales for k in sorted(self.temperatures, reverse=True)]

    @property
    def fitted(self) -> bool:
        return self.choice is not None

    # ---------------------------------------------------------------- fitting
    def _temperature_group(self, model: Any, K: int, noise_model: Any) -> tuple[int, ...]:
        """The reward features the temperature ``k`` scales (``temperature_features``)."""
        if self.temperature_features is None:
            group = temperature_group(model, K)
        elif self.temperature_features == "noise":
            group = tuple(int(j) for j in noise_model.features)
        else:
            group = tuple(self.temperature_features)
        if any(not 0 <= j < K for j in group):
            raise ValueError(f"temperature_features: {list(group)} outside the {K} features")
        return group

    def _search(
        self,
        order: list[tuple[float, float]],
        evaluate: Callable[[float, float], float],
        rank: dict[tuple[float, float], int],
    ) -> str:
        """Evaluates the candidates (R2) by ``search``; returns the search used."""
        search = self.search
        if search == "auto":
            search = "grid" if len(order) <= self.max_grid else "coordinate"
        if search == "grid":
            for ck in order:
                evaluate(*ck)
            return search
        evaluate(0.0, 1.0)
        evaluate(1.0, 1.0)
        c, k = 0.0, 1.0
        for _ in range(len(order)):
            k_new = self._best([(c, y) for y in self.temperatures], evaluate, rank)[1]
            c_new = self._best([(x, k_new) for x in self.edge_scales], evaluate, rank)[0]
            if (c_new, k_new) == (c, k):
                break
            c, k = c_new, k_new
        return search

    def _race_search(
        self,
        order: list[tuple[float, float]],
        race: Callable[[Sequence[tuple[float, float]]], tuple[float, float]],
    ) -> tuple[str, tuple[float, float]]:
        """``search`` with racing lines (R5): ``(search used, choice)``."""
        search = self.search
        if search == "auto":
            search = "grid" if len(order) <= self.max_grid else "coordinate"
        if search == "grid":
            return search, race(order)
        c, k = 0.0, 1.0
        for _ in range(len(order)):
            k_new = race([(c, y) for y in self.temperatures])[1]
            c_new = race([(x, k_new) for x in self.edge_scales])[0]
            if (c_new, k_new) == (c, k):
                break
            c, k = c_new, k_new
        return search, (c, k)

    def _race(
        self,
        cands: Sequence[tuple[float, float]],
        extend: Callable[[float, float, int], dict[str, Any]],
        finish: Callable[[float, float], dict[str, Any]],
        draw_of: np.ndarray,
        rank: Mapping[tuple[float, float], int],
        log: list[dict[str, Any]],
    ) -> tuple[float, float]:
        """One racing line (R5): the winner of ``cands`` (``race_z``)."""
        assert self.race_z is not None
        z = self.race_z
        active = sorted(set(cands), key=rank.__getitem__)
        if self.clean_tolerance is not None:
            for ck in active:
                extend(*ck, 1)
            allowed = [ck for ck in active if finish(*ck).get("allowed", True)]
            active = allowed or active[:1]
        n = 1
        dropped: dict[str, int] = {}
        while True:
            for ck in active:
                extend(*ck, n)
            mask = draw_of < n
            vals = {ck: extend(*ck, n)["values"][mask] for ck in active}
            leader = max(active, key=lambda ck: (float(vals[ck].mean()), -rank[ck]))
            keep = [leader]
            for ck in active:
                if ck == leader:
                    continue
                d = vals[leader] - vals[ck]
                se = _se(d)
                if math.isfinite(se) and float(d.mean()) > z * se:
                    dropped[f"{ck[0]:g},{ck[1]:g}"] = n
                else:
                    keep.append(ck)
            active = sorted(keep, key=rank.__getitem__)
            if len(active) == 1 or n >= self.draws:
                break
            n += 1
        log.append(
            {
                "candidates": [list(ck) for ck in sorted(set(cands), key=rank.__getitem__)],
                "winner": list(leader),
                "draws": n,
                "dropped_after_draws": dropped,
            }
        )
        return leader

    def fit(  # noqa: C901 (one closure per step of (R2)-(R5))
        self,
        model: Any,
        train_mdp: StructuredMDP,
        noise_model: Any,
        *,
        seed: int = 0,
        horizon: int | None = None,
    ) -> RobustPlanner:
        """Chooses ``(c, k)`` by (R2) on noised copies of ``train_mdp``; returns ``self``.

        Args:
            model: the learned model (``reward_of``, ``edge_weights_of``, optional
                ``learning_start``).
            train_mdp: the clean training MDP (its features, dynamics, ``mu0``).
            noise_model: a :class:`salnet.envs.noise.NoiseModel` (``apply(mdp, level, rng)``,
                ``levels``, ``settings()``).
            seed: seeds the validation draws (:func:`validation_key`).
            horizon: planning horizon; default ``train_mdp.horizon``; ``None`` plans the
                stationary policy (discounted).

        Raises:
            ValueError: without a noise model, or for a bad horizon / feature group.
        """
        self._check_noise_model(noise_model)
        t0 = time.perf_counter()
        group = self._temperature_group(model, train_mdp.num_features, noise_model)
        H = train_mdp.horizon if horizon is None else int(horizon)
        if H is not None and H < 1:
            raise ValueError(f"horizon: expected an integer >= 1 or None, got {horizon!r}")
        gamma = train_mdp.discount if self.discount is None else self.discount
        mu0 = self._mu0(model, train_mdp)
        with torch.no_grad():
            clean = model.reward_of(train_mdp).detach()
        levels = [float(p) for p in noise_model.levels]
        copies = []  # (level, draw, noised MDP with mu0)
        for p in levels:
            for d in range(self.draws):
                rng = np.random.default_rng(validation_key(seed, p, d))
                copies.append((p, d, noise_model.apply(train_mdp, p, rng).with_initial(mu0)))
        cache: dict[tuple[float, float], dict[str, Any]] = {}
        clean_mdp = train_mdp.with_initial(mu0)
        at = np.array([p for p, _, _ in copies])
        mass = float(mu0.sum())

        def plan_return(tm: TemperedModel, m: StructuredMDP) -> float:
            with torch.no_grad():
                r = tm.reward_of(m).detach()
                w = tm.edge_weights_of(m).detach()
            plan = (
                self.base_planner.plan_stationary(m, r, w)
                if H is None
                else self.base_planner.plan(m, r, w, H)
            )
            return policy_return(m, plan.policy, clean, start=mu0, discount=gamma)

        with torch.no_grad():  # no positive edge weight anywhere: every c plans as c = 0
            flat = all(
                not bool((model.edge_weights_of(m).detach() > 0).any())
                for m in [clean_mdp, *(m for _, _, m in copies)]
            )

        draw_of = np.array([d for _, d, _ in copies])

        def extend(c: float, k: float, n: int) -> dict[str, Any]:
            """The table row of (c, k), planned on (at least) the copies of draws ``< n``."""
            row = cache.get((c, k))
            if row is None:
                if flat and c > 0:  # exact: the same plans as (0, k)
                    same = extend(0.0, k, n)
                    row = {**copy.deepcopy(same), "edge_scale": c, "same_as_c0": True}
                    cache[(c, k)] = row
                    return row
                row = {"edge_scale": c, "temperature": k, "draws_done": 0}
                row["values"] = np.full(len(copies), np.nan)
                if self.clean_tolerance is not None:
                    tm = TemperedModel(model, edge_scale=c, temperature=k, group=group)
                    row["clean_value"] = plan_return(tm, clean_mdp)
                cache[(c, k)] = row
            if row.get("same_as_c0"):
                same = extend(0.0, k, n)
                if same["draws_done"] > row["draws_done"]:
                    keep = {"edge_scale": c, "same_as_c0": True}
                    row.clear()
                    row.update({**copy.deepcopy(same), **keep})
                return row
            n = min(n, self.draws)
            if row["draws_done"] < n:
                tm = TemperedModel(model, edge_scale=c, temperature=k, group=group)
                for i in np.flatnonzero((draw_of >= row["draws_done"]) & (draw_of < n)):
                    row["values"][i] = plan_return(tm, copies[i][2])
                row["draws_done"] = n
                values = row["values"][draw_of < n]
                row.update(
                    value=float(values.mean()),
                    stderr=_se(values),
                    per_level={
                        f"{p:g}": float(row["values"][(at == p) & (draw_of < n)].mean())
                        for p in levels
                    },
                )
            return row

        def finish(c: float, k: float) -> dict[str, Any]:
            """Gain over (0, 1) on the copies both have, score and clean constraint, (R3)."""
            row = cache[(c, k)]
            ref = extend(0.0, 1.0, 1)  # (0, 1) is in every search's first line
            both = draw_of < min(row["draws_done"], ref["draws_done"])
            gain = row["values"][both] - ref["values"][both]
            row.update(gain=float(gain.mean()), gain_stderr=_se(gain))
            se = row["gain_stderr"] if math.isfinite(row["gain_stderr"]) else 0.0
            row["score"] = row["value"] if self.rule == "mean" else row["gain"] - self.lcb_z * se
            if self.clean_tolerance is not None:
                loss = ref["clean_value"] - row["clean_value"]
                row["clean_loss"] = loss
                row["allowed"] = bool((c, k) == (0.0, 1.0) or loss <= self.clean_tolerance * mass)
            return row

        def evaluate(c: float, k: float) -> float:
            """The rule's score of (c, k) on every copy, (R3); its row of the table is cached."""
            extend(0.0, 1.0, self.draws)
            extend(c, k, self.draws)
            row = finish(c, k)
            return row["score"] if row.get("allowed", True) else -math.inf

        order = self.candidates()
        rank = {ck: i for i, ck in enumerate(order)}
        races: list[dict[str, Any]] = []
        if self.race_z is None:
            evaluate(0.0, 1.0)
            search = self._search(order, evaluate, rank)
            self.choice = self._best(list(cache), evaluate, rank)
        else:

            def race(cands: Sequence[tuple[float, float]]) -> tuple[float, float]:
                return self._race(cands, extend, finish, draw_of, rank, races)

            search, self.choice = self._race_search(order, race)
        for ck in cache:
            finish(*ck)
        for row in cache.values():
            # per copy, in copy order (None: not planned, racing)
            row["values"] = [None if math.isnan(v) else float(v) for v in row["values"]]
        self._group = group
        self._noise_model, self._reference = noise_model, train_mdp
        try:
            self._fitted_for = weakref.ref(model)
        except TypeError:
            self._fitted_for = model
        table = [cache[ck] for ck in sorted(cache, key=rank.__getitem__)]
        chosen = cache[self.choice]
        copies_of = [{"level": p, "draw": d} for p, d, _ in copies]
        self._record = {
            "planner": self.name,
            "base": self.base,
            "choice": {"edge_scale": self.choice[0], "temperature": self.choice[1]},
            "value": chosen["value"],
            "score": chosen["score"],
            "rule": self.rule,
            "lcb_z": self.lcb_z,
            "clean_tolerance": self.clean_tolerance,
            "greedy_value": cache[(0.0, 1.0)]["value"],
            "paper_value": cache[(1.0, 1.0)]["value"] if (1.0, 1.0) in cache else None,
            "temperature_features": list(group),
            "noise_model": _plain(noise_model.settings())
            if hasattr(noise_model, "settings")
            else None,
            "levels": levels,
            "draws": self.draws,
            "seed": int(seed),
            "validation_keys": "salnet.planning.robust.validation_key(seed, level, draw)",
            "search": search,
            "race_z": self.race_z,
            "races": races if self.race_z is not None else None,
            "horizon": H,
            "discount": gamma,
            "start": self.start,
            "options": _plain(self.settings()["options"]),
            "source": "fit",
            "copies": copies_of,
            "adaptive": self.adaptive,
            "evaluated": len(cache),
            "plans": sum(
                (r["draws_done"] * len(levels) + (self.clean_tolerance is not None))
                for r in cache.values()
                if not r.get("same_as_c0")
            ),
            "edge_plans": sum(
                r["draws_done"] * len(levels)
                for (c, _), r in cache.items()
                if c > 0 and not r.get("same_as_c0")
            ),
            "seconds": time.perf_counter() - t0,
            "table": table,
        }
        logger.info(
            "robust: chose edge_scale %g, temperature %g (validation %.4f; (0, 1): %.4f, "
            "(1, 1): %.4f) from %d candidates x %d copies in %.1f s",
            self.choice[0],
            self.choice[1],
            chosen["value"],
            self._record["greedy_value"],
            self._record["paper_value"],
            len(cache),
            len(copies),
            self._record["seconds"],
        )
        return self

    def _check_noise_model(self, noise_model: Any) -> None:
        if noise_model is None or not callable(getattr(noise_model, "apply", None)):
            raise ValueError(
                "planner=robust needs a noise model (the test-time feature noise to expect, "
                "salnet.envs.noise: GridworldNoise, FeatureNoise); got "
                f"{type(noise_model).__name__}. Declare one, or use the base planner "
                f"({self.base!r}) directly"
            )

    @staticmethod
    def _best(
        cands: Sequence[tuple[float, float]],
        value: Callable[[float, float], float],
        rank: Mapping[tuple[float, float], int],
    ) -> tuple[float, float]:
        best, best_v = None, -math.inf
        for ck in sorted(set(cands), key=rank.__getitem__):
            v = value(*ck)
            if v > best_v:  # strict: ties keep the earlier candidate
                best, best_v = ck, v
        assert best is not None
        return best

    def fitted_copy(
        self, model: Any, train_mdp: StructuredMDP, noise_model: Any, **kwargs: Any
    ) -> RobustPlanner:
        """A copy of this (unfitted or fitted) planner fitted to ``model`` (:meth:`fit`)."""
        new = copy.copy(self)
        vars(new).update(
            choice=None, _record=None, _fitted_for=None, _noise_model=None, _reference=None
        )
        return new.fit(model, train_mdp, noise_model, **kwargs)

    def stored_mismatch(
        self,
        stored: Mapping[str, Any],
        train_mdp: StructuredMDP,
        noise_model: Any,
        *,
        horizon: int | None = None,
    ) -> list[str]:
        """What differs between a stored :meth:`record` and the fit this planner would run
        (one line per field: planner options, noise model, horizon, discount, start); empty
        when the stored choice is this planner's. The seed is not compared: the choice belongs
        to the model, whatever seed later evaluates it."""
        H = train_mdp.horizon if horizon is None else int(horizon)
        gamma = train_mdp.discount if self.discount is None else self.discount
        want = {
            "options": _plain(self.settings()["options"]),
            "noise_model": _plain(noise_model.settings())
            if hasattr(noise_model, "settings")
            else None,
            "horizon": H,
            "discount": float(gamma),
            "start": self.start,
        }
        out = []
        for key, value in want.items():
            got = _plain(stored.get(key))
            if key == "discount" and got is not None:
                got = float(got)
            if got != value:
                out.append(f"{key}: stored {json.dumps(got)}, configured {json.dumps(value)}")
        return out

    def for_model(
        self,
        model: Any,
        train_mdp: StructuredMDP,
        noise_model: Any,
        *,
        seed: int = 0,
        horizon: int | None = None,
        stored: Mapping[str, Any] | None = None,
    ) -> RobustPlanner:
        """A copy of this planner for ``model``: the ``stored`` choice (a :meth:`record`, e.g.
        ``checkpoint.pt``'s ``robust``) when it was fitted with this planner's options, noise
        model, horizon and discount (:meth:`stored_mismatch`; ``record()["source"]`` is then
        ``"checkpoint"``, no plan is made); otherwise :meth:`fitted_copy` (``"fit"``), and where
        a stored choice differs, a re-fit logged as a warning naming the differences
        (``"refit"``, the differences in ``record()["stored_mismatch"]``).

        Raises:
            ValueError: as :meth:`fit`, or for a malformed stored record.
        """
        if stored is None:
            return self.fitted_copy(model, train_mdp, noise_model, seed=seed, horizon=horizon)
        self._check_noise_model(noise_model)
        diff = self.stored_mismatch(stored, train_mdp, noise_model, horizon=horizon)
        if diff:
            logger.warning(
                "robust: the stored choice %s was fitted under other settings (%s); re-fitting "
                "on noised copies of the training task with the configured ones",
                stored.get("choice"),
                "; ".join(diff),
            )
            new = self.fitted_copy(model, train_mdp, noise_model, seed=seed, horizon=horizon)
            vars(new)["_record"].update(source="refit", stored_mismatch=diff)
            return new
        try:
            choice = (
                float(stored["choice"]["edge_scale"]),
                float(stored["choice"]["temperature"]),
            )
            group = tuple(int(j) for j in stored["temperature_features"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(
                f"planner=robust: malformed stored choice ({type(exc).__name__}: {exc})"
            ) from None
        if any(not 0 <= j < train_mdp.num_features for j in group):
            raise ValueError(
                f"planner=robust: stored temperature_features {list(group)} outside the "
                f"{train_mdp.num_features} features"
            )
        try:
            ref: Any = weakref.ref(model)
        except TypeError:
            ref = model
        new = copy.copy(self)
        vars(new).update(
            choice=choice,
            _group=group,
            _fitted_for=ref,
            _record={**_plain(stored), "source": "checkpoint"},
            _noise_model=noise_model,
            _reference=train_mdp,
        )
        logger.info("robust: using the stored choice %s (no re-fit)", stored["choice"])
        return new

    def record(self) -> dict[str, Any]:
        """JSON-friendly account of the fit: choice, validation ``table`` (one row per
        candidate evaluated: value, stderr over copies, per-level means), noise model, seed.

        Raises:
            ValueError: if not fitted.
        """
        self._require_fit()
        assert self._record is not None
        return copy.deepcopy(self._record)

    def _mu0(self, model: Any, mdp: StructuredMDP) -> torch.Tensor:
        mu0 = getattr(model, "learning_start", None) if self.start == "model" else None
        if mu0 is not None and tuple(mu0.shape) == (mdp.num_states,):
            return mu0.detach().to(torch.float64).cpu()
        return mdp.initial.detach().cpu()

    def _require_fit(self) -> None:
        if self.choice is None:
            raise ValueError(
                "planner=robust is not fitted: call fit(model, train_mdp, noise_model, seed=...) "
                "first (it chooses the plan-time edge scale and reward temperature on noised "
                "copies of the training task, so it needs a noise model)"
            )

    # ---------------------------------------------------------------- planning
    def estimated_level(self, mdp: StructuredMDP) -> tuple[float | None, float | None]:
        """``(estimate, nearest level)`` of ``mdp``'s noise (``adaptive``, (R4)): the noise
        model's :meth:`~salnet.envs.noise.NoiseModel.estimate_level` against the training task
        and the nearest of ``{0} + levels`` (ties to the lower); ``(None, None)`` where the
        noise model gives no estimate (``None``) or has no ``estimate_level`` (a duck-typed
        noise model: the choice plans every task).

        Raises:
            ValueError: if not fitted.
        """
        self._require_fit()
        noise, ref = self._noise_model, self._reference
        # a user's noise model (duck-typed: ``apply`` / ``levels`` / ``settings``) may have no
        # estimate: it cannot tell a clean task, so the choice plans every task
        estimate = getattr(noise, "estimate_level", None)
        est = None if estimate is None or ref is None else estimate(mdp, ref)
        if est is None:
            return None, None
        grid = sorted({0.0, *(float(p) for p in noise.levels)})
        nearest = min(grid, key=lambda p: (abs(p - est), p))
        return float(est), nearest

    def choice_for(self, mdp: StructuredMDP | None) -> tuple[float, float]:
        """The ``(c, k)`` this planner plans ``mdp`` with: the choice, or with ``adaptive``
        (0, 1) where :meth:`estimated_level` is 0 (R4).

        Raises:
            ValueError: if not fitted.
        """
        self._require_fit()
        assert self.choice is not None
        if self.adaptive and mdp is not None and self.estimated_level(mdp)[1] == 0.0:
            return (0.0, 1.0)
        return self.choice

    def prepare_model(
        self, model: Any, mdp: StructuredMDP | None = None
    ) -> tuple[TemperedModel, Planner]:
        """``(tempered model, base planner)`` for :func:`salnet.planning.plan_with_model`
        (``mdp``: the task to plan, for ``adaptive``; :meth:`choice_for`).

        Raises:
            ValueError: if not fitted, or fitted for another model.
        """
        self._require_fit()
        assert self.choice is not None
        ref = self._fitted_for
        fitted_model = ref() if isinstance(ref, weakref.ref) else ref
        if fitted_model is not model:
            raise ValueError(
                "planner=robust was fitted for another model; fit it (or fitted_copy) for this one"
            )
        c, k = self.choice_for(mdp)
        return TemperedModel(model, edge_scale=c, temperature=k, group=self._group), (
            self.base_planner
        )

    def plan_model(
        self, model: Any, mdp: StructuredMDP, horizon: int | None = None
    ) -> PlanResult | StationaryPlanResult:
        """Plans ``model`` on ``mdp`` with the chosen ``(c, k)`` (``plan_with_model``)."""
        from salnet.planning.with_model import plan_with_model

        return plan_with_model(model, mdp, self, horizon=horizon, start=self.start)

    def _raw(self, mdp: StructuredMDP, edge_weights: Any) -> Any:
        c, k = self.choice_for(mdp)
        if k != 1.0 and self._group:
            raise ValueError(
                f"planner=robust chose reward temperature {k:g}, which rescales the model's "
                "reward features; plan through salnet.plan_with_model(model, mdp, planner) (or "
                "planner.plan_model), not with a bare reward vector"
            )
        w = (
            torch.as_tensor(np.asarray(edge_weights, dtype=np.float64))
            if not isinstance(edge_weights, torch.Tensor)
            else edge_weights
        )
        return c * w

    def plan(
        self,
        mdp: StructuredMDP,
        reward: torch.Tensor | np.ndarray,
        edge_weights: torch.Tensor | np.ndarray,
        horizon: int | None = None,
    ) -> PlanResult:
        """The base planner's plan with the edge weights scaled by the chosen ``c`` (only when
        the chosen temperature is 1; otherwise use :func:`~salnet.planning.plan_with_model`).

        Raises:
            ValueError: if not fitted or the chosen temperature is not 1.
        """
        return self.base_planner.plan(mdp, reward, self._raw(mdp, edge_weights), horizon)

    def plan_stationary(
        self,
        mdp: StructuredMDP,
        reward: torch.Tensor | np.ndarray,
        edge_weights: torch.Tensor | np.ndarray,
        **kwargs: Any,
    ) -> StationaryPlanResult:
        """As :meth:`plan`, for the stationary discounted planner."""
        return self.base_planner.plan_stationary(
            mdp, reward, self._raw(mdp, edge_weights), **kwargs
        )

    def _solve(  # pragma: no cover - never called
        self, scores: np.ndarray, edges: np.ndarray, weights: np.ndarray, init: np.ndarray
    ) -> np.ndarray:
        raise AssertionError("RobustPlanner delegates to its base planner")


def _se(x: np.ndarray) -> float:
    """Standard error of the mean of ``x`` (``nan`` for fewer than two values)."""
    return float(np.std(x, ddof=1) / math.sqrt(len(x))) if len(x) > 1 else float("nan")


def _plain(value: Any) -> Any:
    """``value`` as plain JSON data (tuples as lists, numpy scalars as numbers; NaN kept)."""
    return json.loads(json.dumps(value, default=_json_default))


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not plain data: {value!r}")


def validation_figure(record: Mapping[str, Any]) -> Any:
    """Heatmap of the validation objective (R2) over ``(c, k)`` from :meth:`RobustPlanner.record`
    (candidates not evaluated by a coordinate search are blank), the choice marked."""
    from matplotlib.figure import Figure

    rows = record["table"]
    cs = sorted({r["edge_scale"] for r in rows})
    ks = sorted({r["temperature"] for r in rows}, reverse=True)
    grid = np.full((len(ks), len(cs)), np.nan)
    for r in rows:
        grid[ks.index(r["temperature"]), cs.index(r["edge_scale"])] = r["value"]
    fig = Figure(figsize=(1.2 * len(cs) + 2.5, 0.8 * len(ks) + 1.5), layout="constrained")
    ax = fig.subplots()
    im = ax.imshow(grid, cmap="viridis", aspect="auto")
    ax.set_xticks(range(len(cs)), [f"{c:g}" for c in cs])
    ax.set_yticks(range(len(ks)), [f"{k:g}" for k in ks])
    ax.set_xlabel("edge scale c")
    ax.set_ylabel("reward temperature k")
    ch = record["choice"]
    ax.plot(cs.index(ch["edge_scale"]), ks.index(ch["temperature"]), "r*", markersize=14)
    for i in range(len(ks)):
        for j in range(len(cs)):
            if np.isfinite(grid[i, j]):
                ax.text(j, i, f"{grid[i, j]:.4g}", ha="center", va="center", color="w", fontsize=7)
    ax.set_title("robust: validation return (clean model reward)")
    fig.colorbar(im, ax=ax)
    return fig


PLANNERS["robust"] = RobustPlanner
