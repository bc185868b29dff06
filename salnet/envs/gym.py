"""Gymnasium and seals bridge: structured MDPs from discrete environments, policies for
``env.step``.

Nothing here imports gymnasium, seals or imitation at module level: environments are read by
duck typing (``env.unwrapped.P`` for Gymnasium's toy-text environments, ``transition_matrix`` /
``reward_matrix`` for seals' tabular models), so the core stays free of them. Install the
``gym`` extra (``pip install 'salnet[gym]'``) to run the environments themselves.

**Gymnasium** (:func:`from_gymnasium`): ``P[s][a]`` lists ``(prob, next_state, reward,
terminated)``. Every terminating transition leads to one extra absorbing state ``S`` (index
``env.observation_space.n``) with a single action, a self-loop and reward 0, so the return of a
trajectory in the MDP equals the episode's return in the environment; ``(s, a, s')`` rewards
become the expected reward ``R(s, a) = sum_{s'} T(s, a, s') r(s, a, s')``. Episodes cut by a
``TimeLimit`` are not terminal; the limit is kept as :attr:`BridgedMDP.episode_steps` and is
the evaluation horizon (the paper's section 4.1 evaluates over a fixed horizon too).

Features ``phi(s, a)``, one of

* ``"outcome"`` (default): the distribution of the transition's *outcome kind*, the distinct
  ``(reward, terminated)`` values of the environment (FrozenLake: step, hole, goal; CliffWalking:
  step, cliff, goal; Taxi: step, illegal move, delivery). The true reward is then linear in
  the features, ``R = phi . w_true`` with ``w_true`` the kinds' rewards
  (:attr:`BridgedMDP.true_weights`).
* ``"state"``: a one-hot vector of the state (the reward may be any function of the state).
* an array ``(S, A, K)``, or a callable ``f(state, action) -> (K,)`` evaluated on every pair.

The terminal state's features are zero. Structure graphs (paper section 3.2): ``graph="grid"``
joins 4-neighbouring cells of grid environments (FrozenLake's ``desc``, CliffWalking's 4 x 12
``shape``; Taxi: taxi positions one step apart with the same passenger and destination, not
across the map's walls); ``None`` for no edges; or an ``(E, 2)`` edge array. ``"auto"`` (the
default) is ``"grid"`` where a grid is known and no edges otherwise.

**seals** (:func:`from_seals` / :func:`to_seals`): ``TabularModelPOMDP`` (and ``TabularModelMDP``)
hold dense ``transition_matrix[s, a, s']``, a reward of shape ``(S,)``, ``(S, A)`` or
``(S, A, S)``, ``initial_state_dist``, ``horizon`` and (POMDP) ``observation_matrix[s, o]``.
Features: ``"outcome"`` (default, the distinct reward values, as for Gymnasium),
``"observation"`` (``phi(s, a) = obs(s)``), ``"state"``, an array or a callable. There is no
terminal state. :func:`to_seals` writes a model that seals' ``step``, imitation's MCE tools and
:func:`from_seals` accept: seals has no action sets, so an action not valid in the MDP plays
the row of the state's first valid action (see its docstring); the round trip
``from_seals(to_seals(task))`` is exact (transitions, valid actions, rewards, start, horizon).

**Policies and evaluation**: :class:`TabularPolicy` wraps a (S,) or (H, S) array of actions with
salnet's ``predict(obs, t)`` and stable-baselines3's ``predict(observation, state,
episode_start, deterministic) -> (actions, state)`` (``evaluate_policy``, imitation's
``generate_trajectories``); :class:`SoftTabularPolicy` is a stochastic (S, A) / (H, S, A) table
with the same SB3 protocol, e.g. a learned reward's soft-Q policy
(:meth:`BridgedMDP.as_soft_policy`); :func:`rollout` plays either in a real environment with
``env.step`` (seeded); :meth:`BridgedMDP.expected_return` is the exact counterpart
(``salnet.exact_expected_return``).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
import torch

from salnet.checks import check_positive_int
from salnet.evaluation import exact_expected_return
from salnet.model.graphs import grid_edges
from salnet.model.mdp import StructuredMDP

logger = logging.getLogger(__name__)

__all__ = [
    "DEFAULT_DISCOUNT",
    "DEFAULT_FEATURES",
    "BridgedMDP",
    "RolloutStats",
    "SoftTabularPolicy",
    "TabularPolicy",
    "from_gymnasium",
    "from_seals",
    "grid_graph",
    "rollout",
    "to_seals",
]

FeatureSpec = str | np.ndarray | Callable[[int, int], Sequence[float]]

#: the defaults of the bridge, shared by the API and ``env=gym`` (one place): the learning
#: ``gamma`` and the features. The planner and its discount default to
#: :data:`salnet.planning.DEFAULT_PLANNER` with the MDP's own discount in both.
DEFAULT_DISCOUNT = 0.95
DEFAULT_FEATURES = "outcome"


@dataclass(frozen=True)
class BridgedMDP:
    """A structured MDP built from an environment, with what evaluation needs alongside it.

    Attributes:
        mdp: the :class:`StructuredMDP` (``num_states = S + 1`` when there is a terminal state).
        reward: (P,) expected true reward ``R(s, a)`` per pair (the environment's reward).
        terminal: index of the absorbing terminal state, or ``None`` (seals).
        episode_steps: the environment's episode length (``TimeLimit`` / seals ``horizon``), or
            ``None``; the default horizon of :meth:`expected_return`.
        feature_names: one name per feature.
        true_weights: (K,) weights with ``features @ true_weights == reward`` where the true
            reward is linear in the features (``"outcome"`` features), else ``None``.
        observations: (S, O) seals observation matrix, kept for :func:`to_seals`.
        reduced: (S,) bool, the states reduced to one action because all their actions were
            equivalent (``reduce_equivalent``); any action given there is played as that one.
    """

    mdp: StructuredMDP
    reward: torch.Tensor
    terminal: int | None
    episode_steps: int | None
    feature_names: tuple[str, ...]
    true_weights: np.ndarray | None = None
    observations: np.ndarray | None = None
    reduced: np.ndarray | None = None

    def pinned_weights(self) -> dict[int, float] | None:
        """The reward weights the defaults hold fixed: ``{0: w}``, the first outcome kind (the
        plain step of FrozenLake / CliffWalking / Taxi) at its true reward, where the features
        are ``"outcome"``; ``None`` otherwise.

        A normalisation like the gridworld's fixed goal weight: with terminal states a constant
        reward is not a harmless offset, and one optimal demonstration does not pin it down
        (without it SAL and MaxEnt learn a living reward on FrozenLake and avoid the goal).
        ``salnet.learn(task.mdp, demo, fixed_reward=task.pinned_weights())`` is what
        ``env=gym`` does (``env.pin_first_outcome=true``).
        """
        if self.true_weights is None:
            return None
        return {0: float(self.true_weights[0])}

    @property
    def num_env_states(self) -> int:
        """States of the environment itself (without the terminal state)."""
        return self.mdp.num_states - (self.terminal is not None)

    def expected_return(
        self, policy: Any, *, horizon: int | None = None, discount: float = 1.0
    ) -> float:
        """Exact expected episode return of ``policy`` (S,) or (H, S) from the initial states.

        Args:
            policy: actions over the MDP's states (an env-sized (S_env,) policy is padded with
                the terminal state's only action), or a :class:`TabularPolicy`.
            horizon: steps per episode; default :attr:`episode_steps`.
            discount: ``gamma`` of the return (Gymnasium episodes: 1).
        """
        actions = self.full_policy(policy)
        H = self.episode_steps if horizon is None else horizon
        if H is None:
            if actions.dim() != 2:
                raise ValueError("horizon: the environment has no episode limit; pass horizon=H")
            H = actions.shape[0]
        if actions.dim() == 2:  # as TabularPolicy: steps beyond the plan replay its last row
            rows = torch.arange(int(H)).clamp(max=actions.shape[0] - 1)
            actions = actions[rows]
            H = None
        return exact_expected_return(self.mdp, actions, self.reward, discount=discount, horizon=H)

    def full_policy(self, policy: Any) -> torch.Tensor:
        """Actions over all MDP states: pads an environment-sized policy with the terminal's."""
        if isinstance(policy, TabularPolicy):
            policy = policy.actions
        pol = torch.as_tensor(
            np.asarray(policy) if not isinstance(policy, torch.Tensor) else policy
        )
        if self.terminal is not None and pol.dim() in (1, 2) and pol.shape[-1] == self.terminal:
            pad = torch.zeros(pol.shape[:-1] + (1,), dtype=pol.dtype)
            pol = torch.cat([pol, pad], -1)
        if (
            self.reduced is not None
            and self.reduced.any()
            and pol.dim() in (1, 2)
            and pol.shape[-1] == self.mdp.num_states
            and not pol.dtype.is_floating_point
        ):  # equivalent actions: play the one kept
            states = torch.as_tensor(np.flatnonzero(self.reduced))
            kept = self.mdp.pair_action[self.mdp.state_ptr[states]].to(pol.dtype)
            pol = pol.clone()
            pol[..., states] = kept
        return pol

    def policy(self, actions: Any) -> TabularPolicy:
        """A :class:`TabularPolicy` for ``env.step`` from actions over this MDP's states."""
        return TabularPolicy(self.full_policy(actions), num_states=self.mdp.num_states)

    def as_soft_policy(
        self,
        model: Any,
        *,
        temperature: float = 1.0,
        discount: float | None = None,
        horizon: int | None = None,
        seed: int | None = 0,
    ) -> SoftTabularPolicy:
        """The stochastic (soft-Q, maximum causal entropy) policy of a learned reward.

        ``pi(a | s) = exp((Q(s, a) - V(s)) / tau)`` with ``Q, V`` the soft values of
        ``R / tau`` scaled back (:func:`salnet.learning.mce_irl.soft_value_iteration`):
        ``Q(s, a) = R(s, a) + gamma sum_s' T(s, a, s') V(s')``, ``V(s) = tau log sum_a
        exp(Q(s, a) / tau)`` over the valid actions. With ``tau = 1`` and the MDP's own discount
        this is the policy whose likelihood ``method="mce_irl"`` maximises; for SAL / MaxEnt
        (distributions over deterministic policies, Eq. 4) it is the soft relaxation of the
        greedy plan of the same reward (``tau -> 0``). Edge weights are not used: the
        structure term couples states' actions and has no per-state stochastic policy.

        Args:
            model: a :class:`~salnet.LearnedModel` (its ``reward_of(self.mdp)``), or a reward
                ``(P,)``, ``(S, A)`` or ``(S,)``.
            temperature: ``tau > 0``.
            discount: ``gamma``; default the MDP's (``self.mdp.discount``, 0.95 by default: the
                learning discount).
            horizon: ``None`` (default: the MDP's own; ``None`` there: stationary (S, A)), or H
                for a time-indexed (H, S, A) table (with ``discount=1`` imitation's
                ``mce_partition_fh`` over a seals horizon H).

        Returns:
            A :class:`SoftTabularPolicy` over all ``S x A`` actions (0 for actions invalid in
            the MDP; a reduced state puts all its mass on its kept action).

        Raises:
            ValueError: for ``temperature <= 0``, a reward of the wrong shape or a bad discount.
        """
        from salnet.model.soft import soft_value_iteration

        tau = float(temperature)
        if not (np.isfinite(tau) and tau > 0):
            raise ValueError(f"temperature: expected a number > 0, got {temperature!r}")
        mdp = self.mdp
        if hasattr(model, "reward_of"):
            reward = model.reward_of(mdp).detach()
        else:
            reward = mdp.pair_vector(model, name="model")
        H = mdp.horizon if horizon is None else check_positive_int("horizon", horizon)
        gamma = mdp.discount if discount is None else float(discount)
        _, _, log_pi = soft_value_iteration(
            mdp, reward.to(torch.float64) / tau, discount=gamma, horizon=H
        )
        probs = mdp.to_dense(torch.exp(log_pi).T if H is not None else torch.exp(log_pi))
        probs = probs.permute(2, 0, 1) if H is not None else probs
        return SoftTabularPolicy(probs.cpu().numpy(), seed=seed)


# ---------------------------------------------------------------------------- graphs
def grid_graph(env: Any) -> np.ndarray | None:
    """4-neighbour structure edges of a grid-shaped toy-text environment, or ``None``.

    FrozenLake (``desc``, n x m), CliffWalking (``shape`` 4 x 12), seals' CliffWorld
    (``height`` x ``width``, row-major) and Taxi (taxi positions one step apart with equal
    passenger and destination; no edge through a ``|`` wall of its map).
    """
    u = getattr(env, "unwrapped", env)
    n = _num_states(u)
    if type(u).__name__ == "TaxiEnv" and hasattr(u, "decode") and n == 500:
        desc = np.asarray(u.desc)
        edges = []
        for s in range(n):
            r, c, p, d = u.decode(s)
            if r + 1 < 5:
                edges.append((s, u.encode(r + 1, c, p, d)))
            if c + 1 < 5 and desc[1 + r, 2 * c + 2] != b"|":
                edges.append((s, u.encode(r, c + 1, p, d)))
        return np.sort(np.array(edges, dtype=np.int64), axis=1)
    shape = getattr(u, "shape", None)
    if shape is None and getattr(u, "desc", None) is not None:
        shape = np.asarray(u.desc).shape
    if shape is None and isinstance(getattr(u, "width", None), int):  # seals CliffWorld
        shape = (getattr(u, "height", None), u.width)
        if not isinstance(shape[0], int):
            shape = None
    if shape is not None and len(shape) == 2 and shape[0] * shape[1] == n:
        return grid_edges(int(shape[0]), int(shape[1]))
    return None


def _num_states(u: Any) -> int:
    space = getattr(u, "observation_space", None)
    n = getattr(space, "n", None)
    if n is None:
        P = getattr(u, "P", None)
        n = len(P) if P is not None else None
    if n is None and getattr(u, "transition_matrix", None) is not None:  # a seals POMDP
        n = np.shape(u.transition_matrix)[0]
    if n is None:
        raise TypeError(f"env: expected a discrete observation space (Discrete(n)), got {space!r}")
    return int(n)


def _resolve_graph(env: Any, graph: Any, S: int) -> np.ndarray:
    if isinstance(graph, str):
        if graph not in ("auto", "grid"):
            raise ValueError(
                f"graph: expected 'auto', 'grid', None or an (E, 2) array, got {graph!r}"
            )
        edges = grid_graph(env)
        if edges is None:
            if graph == "grid":
                raise ValueError(
                    f"graph: 'grid' needs a grid-shaped environment (FrozenLake, CliffWalking, "
                    f"Taxi, seals CliffWorld); {type(getattr(env, 'unwrapped', env)).__name__} "
                    f"has none; pass "
                    f"graph=None or an (E, 2) edge array"
                )
            logger.info("no grid known for this environment; no structure edges")
            return np.zeros((0, 2), dtype=np.int64)
        return edges
    if graph is None:
        return np.zeros((0, 2), dtype=np.int64)
    return graph  # validated by StructuredMDP


def _features(
    spec: FeatureSpec, S: int, A: int, named: tuple[str, ...]
) -> tuple[np.ndarray, tuple[str, ...]]:
    """(S, A, K) features and their names from ``"state"``, an array or a callable."""
    if isinstance(spec, str):
        if spec != "state":
            raise ValueError(
                f"features: expected {' or '.join(map(repr, named))}, an (S, A, K) array or a "
                f"callable f(state, action), got {spec!r}"
            )
        return np.repeat(np.eye(S)[:, None, :], A, axis=1), tuple(f"state={s}" for s in range(S))
    if callable(spec):
        rows = [[np.asarray(spec(s, a), dtype=np.float64) for a in range(A)] for s in range(S)]
        shapes = {r.shape for row in rows for r in row}
        if len(shapes) != 1 or len(next(iter(shapes))) != 1:
            raise ValueError(
                f"features: the callable must return one (K,) vector per (state, action), "
                f"got shapes {sorted(shapes)}"
            )
        arr = np.array(rows)
    elif isinstance(spec, torch.Tensor):
        arr = spec.detach().cpu().numpy().astype(np.float64)
    else:
        arr = np.asarray(spec, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[:2] != (S, A):
        raise ValueError(f"features: expected an array of shape ({S}, {A}, K), got {arr.shape}")
    return arr, tuple(f"f{k}" for k in range(arr.shape[2]))


# ---------------------------------------------------------------------------- gymnasium
def _outcome(entry: Any, s: int, a: int, S: int) -> tuple[float, int, float, bool]:
    """One ``(prob, next_state, reward, terminated)`` entry of ``env.unwrapped.P[s][a]``,
    checked: finite numbers, ``prob >= 0`` and (for ``prob > 0``) a next state in ``[0, S)``.

    Raises:
        ValueError: naming ``env.P[s][a]`` and the entry.
    """
    try:
        p, nxt, r, done = entry[:4]
    except (TypeError, ValueError):
        raise ValueError(
            f"env.P[{s}][{a}]: expected (prob, next_state, reward, terminated) tuples, "
            f"got {entry!r}"
        ) from None
    try:
        p, r, nxt = float(p), float(r), int(nxt)
    except (TypeError, ValueError, OverflowError):  # int(inf) overflows
        raise ValueError(
            f"env.P[{s}][{a}]: expected (prob, next_state, reward, terminated) "
            f"numbers, got {entry!r}"
        ) from None
    if not (np.isfinite(p) and np.isfinite(r)) or p < 0:
        raise ValueError(
            f"env.P[{s}][{a}]: probability {p} and reward {r} must be finite, the probability >= 0"
        )
    if p != 0 and not 0 <= nxt < S:
        raise ValueError(f"env.P[{s}][{a}]: next state {nxt} outside [0, {S})")
    return p, nxt, r, done


def from_gymnasium(
    env: Any,
    *,
    features: FeatureSpec = DEFAULT_FEATURES,
    discount: float = DEFAULT_DISCOUNT,
    horizon: int | None = None,
    graph: str | np.ndarray | None = "auto",
    initial: np.ndarray | None = None,
    reduce_equivalent: bool = True,
) -> BridgedMDP:
    """A :class:`BridgedMDP` from any discrete Gymnasium environment with ``unwrapped.P``.

    Args:
        env: e.g. ``gymnasium.make("FrozenLake-v1")``; ``env.unwrapped.P[s][a]`` must list
            ``(prob, next_state, reward, terminated)`` tuples.
        features: ``"outcome"``, ``"state"``, an (S, A, K) array or a callable ``f(s, a)``
            (see the module docstring).
        discount: ``gamma`` of the MDP's objective (learning and planning); evaluation in
            the environment is undiscounted (:meth:`BridgedMDP.expected_return`).
        horizon: a finite horizon for the MDP's objective instead (None: discounted).
        graph: ``"auto"``, ``"grid"``, ``None`` or an (E, 2) edge array over env states.
        initial: (S,) start distribution; default the environment's ``initial_state_distrib``.
            (The *evaluation* start: learning uses its own, see :mod:`salnet.model.start`.)
        reduce_equivalent: states whose actions are all equivalent (FrozenLake's holes and
            goal: every action ends the episode) keep one action and lose their structure
            edges (:meth:`StructuredMDP.without_equivalent_actions`): their action is no
            evidence, and an edge to them would reward agreeing with an arbitrary label.

    Returns:
        The bridged MDP; state ``S`` (= ``observation_space.n``) is the absorbing terminal.

    Raises:
        TypeError: if the environment has no tabular model ``P`` or a non-discrete space.
        ValueError: for inconsistent probabilities or bad feature / graph / initial arguments.
    """
    u = getattr(env, "unwrapped", env)
    model: Any = getattr(u, "P", None)  # P[s][a]: the tabular model, checked next
    if not hasattr(model, "__getitem__"):
        raise TypeError(
            f"env: expected a discrete environment with a tabular model env.unwrapped.P "
            f"(Gymnasium toy-text: FrozenLake, CliffWalking, Taxi), got {type(u).__name__}"
        )
    S = _num_states(u)
    A = getattr(getattr(u, "action_space", None), "n", None)
    if not isinstance(A, (int, np.integer)) or isinstance(A, bool) or A < 1 or S < 1:
        raise TypeError(
            f"env: expected Discrete(n >= 1) observation and action spaces, got {S} states "
            f"and {A!r} actions"
        )
    A = int(A)
    term = S
    rows, cols, probs = [], [], []
    reward = np.zeros((S, A))
    kinds: dict[tuple[float, bool], int] = {}
    kind_rows, kind_cols, kind_probs = [], [], []
    for s in range(S):
        for a in range(A):
            try:
                outcomes = list(model[s][a])
            except (KeyError, IndexError, TypeError):
                raise ValueError(f"env.P: no entry for state {s}, action {a}") from None
            for entry in outcomes:
                p, nxt, r, done = _outcome(entry, s, a, S)
                if p == 0:
                    continue
                rows.append(s * A + a)
                cols.append(term if done else nxt)
                probs.append(p)
                reward[s, a] += p * r
                k = kinds.setdefault((float(r), bool(done)), len(kinds))
                kind_rows.append(s * A + a)
                kind_cols.append(k)
                kind_probs.append(p)
    P = S * A + 1
    rows.append(S * A)
    cols.append(term)
    probs.append(1.0)
    trans = sp.csr_matrix((probs, (rows, cols)), shape=(P, S + 1))  # sums duplicates
    true_w = None
    if isinstance(features, str) and features == "outcome":
        order = sorted(kinds, key=kinds.__getitem__)
        phi = (
            sp.csr_matrix((kind_probs, (kind_rows, kind_cols)), shape=(S * A, len(kinds)))
            .toarray()
            .reshape(S, A, -1)
        )
        names = tuple(f"reward={r:g}{', terminal' if d else ''}" for r, d in order)
        true_w = np.array([r for r, _ in order])
    else:
        phi, names = _features(features, S, A, ("outcome", "state"))
    K = phi.shape[2]
    feats = np.vstack([phi.reshape(S * A, K), np.zeros((1, K))])
    if initial is None:
        initial = getattr(u, "initial_state_distrib", None)
        if initial is None:
            raise ValueError(
                f"initial: {type(u).__name__} has no initial_state_distrib; pass initial=(S,)"
            )
    mu0 = (
        np.append(np.asarray(initial, dtype=np.float64).reshape(-1), 0.0)
        if np.size(initial) == S
        else np.asarray(initial, dtype=np.float64)
    )
    edges = _resolve_graph(env, graph, S)
    pair_state = np.append(np.repeat(np.arange(S), A), S)
    pair_action = np.append(np.tile(np.arange(A), S), 0)
    mdp = StructuredMDP.from_pairs(
        pair_state,
        pair_action,
        trans,
        feats,
        edges,
        mu0,
        discount,
        num_states=S + 1,
        num_actions=A,
        horizon=horizon,
    )
    spec = getattr(env, "spec", None)
    steps = getattr(spec, "max_episode_steps", None)
    pair_reward = mdp.pair_vector(np.append(reward.reshape(-1), 0.0))
    reduced = None
    if reduce_equivalent:
        reduced = mdp.equivalent_action_states()
        mdp, kept = mdp.without_equivalent_actions()
        pair_reward = pair_reward[torch.as_tensor(kept)]
    return BridgedMDP(mdp, pair_reward, term, steps, names, true_w, reduced=reduced)


# ---------------------------------------------------------------------------- seals
def from_seals(
    env: Any,
    *,
    features: FeatureSpec = DEFAULT_FEATURES,
    discount: float = DEFAULT_DISCOUNT,
    horizon: int | None = None,
    graph: str | np.ndarray | None = "auto",
    reduce_equivalent: bool = True,
) -> BridgedMDP:
    """A :class:`BridgedMDP` from a seals ``TabularModelPOMDP`` / ``TabularModelMDP``.

    Args:
        env: the seals environment (or a Gymnasium wrapper around it, e.g.
            ``gymnasium.make("seals/CliffWorld7x4-v0")``; ``import seals`` registers the ids).
        features: ``"outcome"`` (default, as :func:`from_gymnasium`: the distribution of the
            transition's reward value, the distinct values of ``reward_matrix`` in order of
            first appearance, so ``R = phi . true_weights`` exactly and
            :meth:`BridgedMDP.pinned_weights` applies), ``"observation"`` (``phi(s, a) =
            observation_matrix[s]``; one-hot states for a ``TabularModelMDP``), ``"state"``, an
            (S, A, K) array or a callable.
        discount, horizon: the MDP's objective (default discounted; the environment's own
            episode length is kept as ``episode_steps`` for evaluation).
        graph: ``"auto"`` (the 4-neighbour grid of seals' CliffWorld, ``height x width``
            row-major; no edges for other seals models, which carry no geometry), ``"grid"``,
            ``None`` or an (E, 2) edge array.
        reduce_equivalent: as in :func:`from_gymnasium`.

    Returns:
        The bridged MDP (no terminal state) with ``reward`` the expected ``R(s, a)``.
    """
    u = getattr(env, "unwrapped", env)
    T = getattr(u, "transition_matrix", None)
    Rm = getattr(u, "reward_matrix", None)
    if T is None or Rm is None:
        raise TypeError(
            f"env: expected a seals tabular model with transition_matrix and reward_matrix, got "
            f"{type(u).__name__}"
        )
    T = np.asarray(T, dtype=np.float64)
    if T.ndim != 3 or T.shape[0] != T.shape[2]:
        raise ValueError(f"env.transition_matrix: expected shape (S, A, S), got {T.shape}")
    S, A, _ = T.shape
    Rm = np.asarray(Rm, dtype=np.float64)
    if Rm.shape == (S, A, S):
        R = (T * Rm).sum(-1)
    elif Rm.shape in ((S, A), (S,)):
        R = np.broadcast_to(Rm.reshape(S, -1), (S, A))
    else:
        raise ValueError(
            f"env.reward_matrix: expected shape ({S},), ({S}, {A}) or ({S}, {A}, {S}), "
            f"got {Rm.shape}"
        )
    obs = getattr(u, "observation_matrix", None)
    obs = np.eye(S) if obs is None else np.asarray(obs)
    if obs.ndim != 2 or obs.shape[0] != S:
        raise ValueError(
            f"env.observation_matrix: expected shape ({S}, O) (one row per state), got {obs.shape}"
        )
    true_w = None
    if isinstance(features, str) and features == "observation":
        phi = np.repeat(obs[:, None, :].astype(np.float64), A, axis=1)
        names = tuple(f"obs{k}" for k in range(obs.shape[1]))
    elif isinstance(features, str) and features == "outcome":
        phi, true_w = _reward_kinds(T, Rm if Rm.ndim == 3 else R)
        names = tuple(f"reward={r:g}" for r in true_w)
    else:
        phi, names = _features(features, S, A, ("outcome", "observation", "state"))
    mu0 = getattr(u, "initial_state_dist", None)
    mu0 = np.eye(S)[0] if mu0 is None else np.asarray(mu0, dtype=np.float64)
    edges = _resolve_graph(env, graph, S)
    mdp = StructuredMDP(T, phi, edges, mu0, discount, horizon=horizon)
    reward = mdp.pair_vector(R)
    reduced = None
    if reduce_equivalent:
        reduced = mdp.equivalent_action_states()
        mdp, kept = mdp.without_equivalent_actions()
        reward = reward[torch.as_tensor(kept)]
    return BridgedMDP(
        mdp,
        reward,
        None,
        getattr(u, "horizon", None),
        names,
        true_w,
        observations=obs,
        reduced=reduced,
    )


def _reward_kinds(T: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outcome features of a seals model: ``phi[s, a, k]`` the probability that the transition's
    reward is the k-th distinct value (first-appearance order); ``R`` is (S, A) or (S, A, S)."""
    S, A, _ = T.shape
    if R.ndim == 2:
        vals, first, inv = np.unique(R.reshape(-1), return_index=True, return_inverse=True)
        order = np.argsort(first, kind="stable")
        rank = np.empty_like(order)
        rank[order] = np.arange(len(order))
        phi = np.eye(len(vals))[rank[inv]].reshape(S, A, -1)
        return phi, vals[order]
    live = T > 0
    vals, first, inv = np.unique(R[live], return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    s, a, _ = np.nonzero(live)
    phi = np.zeros((S, A, len(vals)))
    np.add.at(phi, (s, a, rank[inv]), T[live])
    return phi, vals[order]


def to_seals(bridged: BridgedMDP) -> Any:
    """The seals ``TabularModelPOMDP`` of a bridged MDP (dense arrays; small MDPs only).

    What seals' ``step``, imitation's ``mce_partition_fh`` / ``mce_occupancy_measures`` /
    ``MCEIRL`` and :func:`from_seals` need from it, and how each field is written:

    * ``transition_matrix[s, a, s']``: ``T``, every row a distribution. seals has no action
      sets, so an action that is not valid at ``s`` in the MDP (the terminal state's actions but
      0, the actions of a state reduced by ``reduce_equivalent``) gets the row of the state's
      first valid action: the action salnet plays there (:meth:`BridgedMDP.full_policy`), whose
      outcome was, for a reduced state, that of every action anyway.
    * ``reward_matrix``: ``R(s, a)`` with the same copies, written ``(S,)`` when it does not
      depend on the action (imitation's soft Bellman backup ``mce_partition_fh`` accepts state
      rewards only; with an ``(S, A)`` reward pass it ``reward=`` or give
      ``mce_occupancy_measures`` a policy ``pi=``).
    * ``initial_state_dist``: ``mdp.initial`` normalised (the evaluation start).
    * ``horizon``: :attr:`BridgedMDP.episode_steps`, else the MDP's own ``horizon`` (imitation's
      MCE tools need a finite one).
    * ``observation_matrix``: the stored seals observations, else one-hot states ``(S, S)``.

    ``from_seals(to_seals(task))`` gives back the task's transitions, rewards, valid actions,
    start distribution and horizon exactly when every state has either all its actions valid
    or only its action 0 (the terminal state, a state reduced by ``reduce_equivalent``: true of
    every :func:`from_gymnasium` / :func:`from_seals` task; tested, also on random MDPs), and
    no two valid actions of a state are equivalent; the features are ``from_seals``' own (seals
    stores none per action), and the
    terminal state becomes an ordinary absorbing state. Needs seals (the ``gym`` extra).
    """
    from seals.base_envs import TabularModelPOMDP

    mdp = bridged.mdp
    T = mdp.dense_transitions().cpu().numpy()
    R = mdp.to_dense(bridged.reward).cpu().numpy()
    invalid_s, invalid_a = np.nonzero(~mdp.action_mask().cpu().numpy())
    kept = mdp.pair_action[mdp.state_ptr[:-1]].cpu().numpy()  # each state's first valid action
    T[invalid_s, invalid_a] = T[invalid_s, kept[invalid_s]]
    R[invalid_s, invalid_a] = R[invalid_s, kept[invalid_s]]
    reward = R[:, 0].copy() if np.all(R == R[:, :1]) else R
    obs = bridged.observations if bridged.observations is not None else np.eye(mdp.num_states)
    mu0 = mdp.initial.cpu().numpy()
    return TabularModelPOMDP(
        transition_matrix=T,
        observation_matrix=np.asarray(obs),
        reward_matrix=reward,
        horizon=bridged.episode_steps if bridged.episode_steps is not None else mdp.horizon,
        initial_state_dist=mu0 / mu0.sum(),
    )


# ---------------------------------------------------------------------------- policies, rollouts
_UNSET: Any = object()  # marks an argument of the stable-baselines3 protocol not given


def _state_indices(obs: Any, num_states: int) -> np.ndarray:
    s = np.asarray(obs)
    if s.dtype.kind not in "iu" or (s.size and (s.min() < 0 or s.max() >= num_states)):
        raise ValueError(
            f"obs: expected state indices in [0, {num_states}), got {obs!r} "
            f"(for seals POMDPs wrap the env in seals.base_envs.ExposePOMDPStateWrapper)"
        )
    return s


def _steps_of(n: int, state: Any, episode_start: Any) -> np.ndarray:
    """Per-environment time steps of the SB3 recurrent-state convention ``state = (t,)``."""
    if state is None:
        t = np.zeros(n, dtype=np.int64)
    else:
        try:
            t = np.array(state[0], dtype=np.int64).reshape(-1)
        except (TypeError, IndexError, ValueError):
            raise ValueError(
                f"state: expected None or the (t,) tuple this policy returned, got {state!r}"
            ) from None
        if len(t) != n:
            raise ValueError(f"state: {len(t)} time steps for {n} observations")
    if episode_start is not None:
        start = np.asarray(episode_start, dtype=bool).reshape(-1)
        if len(start) != n:
            raise ValueError(f"episode_start: expected {n} flags, got shape {start.shape}")
        t[start] = 0
    return t


class TabularPolicy:
    """A deterministic tabular policy for a Gymnasium loop and for stable-baselines3 / imitation.

    Two call forms share :meth:`predict` (and ``__call__``):

    * salnet's ``predict(obs, t=0) -> action``: one state index (or an array of them) at
      step ``t``; returns an int (array for arrays).
    * stable-baselines3's ``BasePolicy.predict(observation, state=None, episode_start=None,
      deterministic=True) -> (actions, state)``, used by
      ``stable_baselines3.common.evaluation.evaluate_policy`` (keywords) and
      ``imitation.data.rollout.generate_trajectories`` (``policy(obs, state, episode_start)``):
      ``observation`` holds one state index per vectorised environment, the recurrent
      ``state`` is the tuple ``(t,)`` of each environment's time step (reset where
      ``episode_start`` is true), so (H, S) plans play their step ``t``.

    The SB3 form is chosen when ``state``, ``episode_start`` or ``deterministic`` is given, or
    the second argument is ``None`` / a tuple; an integer second argument is salnet's ``t``.
    ``deterministic`` is accepted and ignored (the policy is deterministic).

    Args:
        actions: (S,) stationary actions, or (H, S) with ``actions[t, s]`` played at step t
            (e.g. an Algorithm 2 plan); steps ``t >= H`` replay the last row.
        num_states: the number of states (default ``actions.shape[-1]``).

    Example:
        ``obs, _ = env.reset(seed=0); obs, r, term, trunc, _ = env.step(policy.predict(obs, t))``;
        ``evaluate_policy(policy, DummyVecEnv([...]), n_eval_episodes=100)``.
    """

    def __init__(self, actions: Any, *, num_states: int | None = None) -> None:
        a = (
            actions.detach().cpu().numpy()
            if isinstance(actions, torch.Tensor)
            else np.asarray(actions)
        )
        if a.ndim not in (1, 2) or a.size == 0 or a.dtype.kind not in "iu":
            raise ValueError(
                f"actions: expected integer actions of shape (S,) or (H, S), got {a.dtype} "
                f"{a.shape}"
            )
        if num_states is not None and a.shape[-1] != num_states:
            raise ValueError(
                f"actions: expected {num_states} states in the last axis, got {a.shape}"
            )
        self.actions = a.astype(np.int64)

    @property
    def num_states(self) -> int:
        return self.actions.shape[-1]

    def _row(self, t: int) -> np.ndarray:
        return (
            self.actions
            if self.actions.ndim == 1
            else self.actions[min(int(t), len(self.actions) - 1)]
        )

    def predict(
        self,
        observation: Any,
        state: Any = _UNSET,
        episode_start: Any = _UNSET,
        deterministic: Any = _UNSET,
        *,
        t: int | None = None,
    ) -> Any:
        """The action for ``observation`` (salnet form) or ``(actions, state)`` (SB3 form).

        Args:
            observation: state index or indices.
            state: salnet form: the step ``t`` (positional); SB3 form: ``None`` or ``(t,)``.
            episode_start: SB3 form: (n_envs,) bools, true where an episode starts.
            deterministic: SB3 form; ignored.
            t: salnet form, by keyword.

        Raises:
            ValueError: for observations that are not state indices in ``[0, S)`` or a
                recurrent state that is not this policy's ``(t,)``.
        """
        sb3 = (
            episode_start is not _UNSET
            or deterministic is not _UNSET
            or state is None
            or isinstance(state, tuple)
        )
        if not sb3:
            step = t if t is not None else (0 if state is _UNSET else state)
            out = self._row(int(step))[_state_indices(observation, self.num_states)]
            return int(out) if out.ndim == 0 else out
        s = _state_indices(observation, self.num_states).reshape(-1)
        steps = _steps_of(
            len(s),
            None if state is _UNSET else state,
            None if episode_start is _UNSET else episode_start,
        )
        acts = np.array(
            [self._row(ti)[si] for si, ti in zip(s, steps, strict=False)], dtype=np.int64
        )
        return acts, (steps + 1,)

    __call__ = predict

    def as_imitation_policy(self) -> Callable[..., tuple[np.ndarray, tuple[np.ndarray]]]:
        """``policy(obs, state, episode_start) -> (actions, state)``: :meth:`predict` in its SB3
        form (kept for older code; the policy itself is accepted by imitation and SB3)."""

        def policy(
            obs: Any, state: Any = None, episode_start: Any = None
        ) -> tuple[np.ndarray, tuple[np.ndarray]]:
            return self.predict(obs, state=state, episode_start=episode_start)

        return policy


class SoftTabularPolicy:
    """A stochastic tabular policy ``pi(a | s)`` with the stable-baselines3 ``predict`` protocol.

    Args:
        probs: (S, A) stationary action probabilities, or (H, S, A) time-indexed ones (steps
            ``t >= H`` replay the last); every row non-negative and summing to 1.
        seed: seeds the ``np.random.Generator`` used when sampling (``deterministic=False``).

    Attributes:
        probs: the (S, A) or (H, S, A) float64 table (imitation's
            ``mce_irl.TabularPolicy(pi=...)`` takes the (H, S, A) form, :meth:`time_indexed`).
    """

    def __init__(self, probs: Any, *, seed: int | None = 0) -> None:
        p = probs.detach().cpu().numpy() if isinstance(probs, torch.Tensor) else np.asarray(probs)
        if p.ndim not in (2, 3) or p.size == 0:
            raise ValueError(f"probs: expected shape (S, A) or (H, S, A), got {p.shape}")
        p = p.astype(np.float64)
        if not np.all(np.isfinite(p)) or p.min() < 0:
            raise ValueError("probs: expected finite probabilities >= 0")
        err = np.abs(p.sum(-1) - 1)
        if err.max() > 1e-8:
            idx = np.unravel_index(int(np.argmax(err)), err.shape)
            raise ValueError(
                f"probs: row {tuple(int(i) for i in idx)} sums to {p.sum(-1)[idx]:.6g}, expected 1"
            )
        self.probs = p
        self.rng = np.random.default_rng(seed)

    @property
    def num_states(self) -> int:
        return self.probs.shape[-2]

    def time_indexed(self, horizon: int) -> np.ndarray:
        """(H, S, A) probabilities for steps ``0..H-1`` (imitation's ``pi[t, s, a]``)."""
        horizon = check_positive_int("horizon", horizon)
        if self.probs.ndim == 2:
            return np.broadcast_to(self.probs, (horizon,) + self.probs.shape).copy()
        rows = np.minimum(np.arange(horizon), len(self.probs) - 1)
        return self.probs[rows]

    def action_probabilities(self, observation: Any, t: int = 0) -> np.ndarray:
        """(A,) or (n, A) probabilities at state index / indices ``observation``, step ``t``."""
        s = _state_indices(observation, self.num_states)
        table = self.probs if self.probs.ndim == 2 else self.probs[min(int(t), len(self.probs) - 1)]
        return table[s]

    def predict(
        self,
        observation: Any,
        state: tuple[Any, ...] | None = None,
        episode_start: Any = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray]]:
        """SB3 ``BasePolicy.predict``: one action per state index in ``observation``, sampled
        (or the most probable with ``deterministic=True``); ``state`` is ``(t,)`` as in
        :class:`TabularPolicy`."""
        s = _state_indices(observation, self.num_states).reshape(-1)
        steps = _steps_of(len(s), state, episode_start)
        acts = np.empty(len(s), dtype=np.int64)
        for i, (si, ti) in enumerate(zip(s, steps, strict=False)):
            p = self.action_probabilities(int(si), int(ti))
            acts[i] = int(np.argmax(p)) if deterministic else int(self.rng.choice(len(p), p=p))
        return acts, (steps + 1,)

    __call__ = predict


@dataclass(frozen=True)
class RolloutStats:
    """Returns of seeded ``env.step`` episodes: ``mean``, ``stderr`` (ddof 1) and (N,)
    ``returns``."""

    mean: float
    stderr: float
    returns: np.ndarray
    lengths: np.ndarray


def rollout(
    env: Any,
    policy: TabularPolicy | SoftTabularPolicy | Callable[[Any, int], Any],
    *,
    episodes: int,
    seed: int,
    max_steps: int | None = None,
    discount: float = 1.0,
) -> RolloutStats:
    """Plays ``episodes`` episodes in the real environment with ``env.step``.

    The first ``env.reset(seed=seed)`` seeds the environment's generator once; later episodes
    call ``env.reset()`` (Gymnasium's seeding convention), so one seed fixes every episode.
    An episode ends when the environment terminates or truncates (its ``TimeLimit``), or after
    ``max_steps`` steps.

    Args:
        env: a Gymnasium environment (wrappers included).
        policy: a :class:`TabularPolicy`, a :class:`SoftTabularPolicy` (sampled with its own
            generator) or any callable ``(obs, t) -> action``.
        episodes: N >= 1.
        seed: the seed of the first reset.
        max_steps: an extra step limit (needed for environments without a ``TimeLimit``).
        discount: ``gamma`` of the return.
    """
    episodes = check_positive_int("episodes", episodes)
    if max_steps is None and getattr(getattr(env, "spec", None), "max_episode_steps", None) is None:
        raise ValueError("max_steps: the environment has no TimeLimit; pass max_steps=H")
    act: Callable[[Any, int], Any]
    if isinstance(policy, SoftTabularPolicy):

        def act_soft(obs: Any, t: int) -> int:
            return int(policy.predict(np.array([obs]), (np.array([t]),))[0][0])

        act = act_soft
    else:
        act = policy.predict if isinstance(policy, TabularPolicy) else policy
    returns, lengths = np.zeros(episodes), np.zeros(episodes, dtype=np.int64)
    for i in range(episodes):
        obs, _ = env.reset(seed=int(seed)) if i == 0 else env.reset()
        t, total, done = 0, 0.0, False
        while not done and (max_steps is None or t < max_steps):
            obs, r, terminated, truncated, _ = env.step(act(obs, t))
            total += discount**t * float(r)
            t += 1
            done = terminated or truncated
        returns[i], lengths[i] = total, t
    se = float(returns.std(ddof=1)) / math.sqrt(episodes) if episodes > 1 else 0.0
    return RolloutStats(float(returns.mean()), se, returns, lengths)
