"""Gymnasium and seals bridge: structured MDPs from discrete environments, policies for ``env.step``.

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
``(S, A, S)``, ``initial_state_dist``, ``horizon`` and (POMDP) ``observation_matrix[s, o]``,
which are the default features ``phi(s, a) = obs(s)``. There is no terminal state.

**Policies and evaluation**: :class:`TabularPolicy` wraps a (S,) or (H, S) array of actions with
``predict(obs, t)``; :func:`rollout` plays it in a real environment with ``env.step`` (seeded);
:meth:`BridgedMDP.expected_return` is the exact counterpart (``salnet.exact_expected_return``).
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


# ---------------------------------------------------------------------------- graphs
def grid_graph(env: Any) -> np.ndarray | None:
    """4-neighbour structure edges of a grid-shaped toy-text environment, or ``None``.

    FrozenLake (``desc``, n x m), CliffWalking (``shape`` 4 x 12) and Taxi (taxi positions one
    step apart with equal passenger and destination; no edge through a ``|`` wall of its map).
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
    if shape is not None and len(shape) == 2 and shape[0] * shape[1] == n:
        return grid_edges(int(shape[0]), int(shape[1]))
    return None


def _num_states(u: Any) -> int:
    space = getattr(u, "observation_space", None)
    n = getattr(space, "n", None)
    if n is None:
        P = getattr(u, "P", None)
        n = len(P) if P is not None else None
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
                    f"Taxi); {type(getattr(env, 'unwrapped', env)).__name__} has none; pass "
                    f"graph=None or an (E, 2) edge array"
                )
            logger.info("from_gymnasium: no grid known for this environment; no structure edges")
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
    model = getattr(u, "P", None)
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
                try:
                    p, nxt, r, done = entry[:4]
                except (TypeError, ValueError):
                    raise ValueError(
                        f"env.P[{s}][{a}]: expected (prob, next_state, reward, terminated) tuples, "
                        f"got {entry!r}"
                    ) from None
                try:
                    p, r, nxt = float(p), float(r), int(nxt)
                except (TypeError, ValueError):
                    raise ValueError(
                        f"env.P[{s}][{a}]: expected (prob, next_state, reward, terminated) "
                        f"numbers, got {entry!r}"
                    ) from None
                if not (np.isfinite(p) and np.isfinite(r)) or p < 0:
                    raise ValueError(
                        f"env.P[{s}][{a}]: probability {p} and reward {r} must be "
                        f"finite, the probability >= 0"
                    )
                if p == 0:
                    continue
                if not 0 <= nxt < S:
                    raise ValueError(f"env.P[{s}][{a}]: next state {nxt} outside [0, {S})")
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
        order = sorted(kinds, key=kinds.get)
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
    r = mdp.pair_vector(np.append(reward.reshape(-1), 0.0))
    reduced = None
    if reduce_equivalent:
        reduced = mdp.equivalent_action_states()
        mdp, kept = mdp.without_equivalent_actions()
        r = r[torch.as_tensor(kept)]
    return BridgedMDP(mdp, r, term, steps, names, true_w, reduced=reduced)


# ---------------------------------------------------------------------------- seals
def from_seals(
    env: Any,
    *,
    features: FeatureSpec = "observation",
    discount: float = DEFAULT_DISCOUNT,
    horizon: int | None = None,
    graph: np.ndarray | None = None,
    reduce_equivalent: bool = True,
) -> BridgedMDP:
    """A :class:`BridgedMDP` from a seals ``TabularModelPOMDP`` / ``TabularModelMDP``.

    Args:
        env: the seals environment (or a Gymnasium wrapper around it).
        features: ``"observation"`` (``phi(s, a) = observation_matrix[s]``; one-hot states for
            a ``TabularModelMDP``), ``"state"``, an (S, A, K) array or a callable.
        discount, horizon: the MDP's objective (default discounted; the environment's own
            episode length is kept as ``episode_steps`` for evaluation).
        graph: optional (E, 2) structure edges (seals models carry no geometry).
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
    if isinstance(features, str) and features == "observation":
        phi = np.repeat(obs[:, None, :].astype(np.float64), A, axis=1)
        names = tuple(f"obs{k}" for k in range(obs.shape[1]))
    else:
        phi, names = _features(features, S, A, ("observation", "state"))
    mu0 = getattr(u, "initial_state_dist", None)
    mu0 = np.eye(S)[0] if mu0 is None else np.asarray(mu0, dtype=np.float64)
    edges = np.zeros((0, 2), dtype=np.int64) if graph is None else graph
    mdp = StructuredMDP(T, phi, edges, mu0, discount, horizon=horizon)
    reward = mdp.pair_vector(R)
    reduced = None
    if reduce_equivalent:
        reduced = mdp.equivalent_action_states()
        mdp, kept = mdp.without_equivalent_actions()
        reward = reward[torch.as_tensor(kept)]
    return BridgedMDP(
        mdp, reward, None, getattr(u, "horizon", None), names, observations=obs, reduced=reduced
    )


def to_seals(bridged: BridgedMDP) -> Any:
    """The seals ``TabularModelPOMDP`` of a bridged MDP (dense arrays; small MDPs only).

    ``transition_matrix = T``, ``reward_matrix = R(s, a)``, ``initial_state_dist = mu0``,
    ``observation_matrix`` the stored observations (or one-hot states), ``horizon =
    episode_steps``. Needs seals (the ``gym`` extra).
    """
    from seals.base_envs import TabularModelPOMDP

    mdp = bridged.mdp
    obs = bridged.observations if bridged.observations is not None else np.eye(mdp.num_states)
    return TabularModelPOMDP(
        transition_matrix=mdp.dense_transitions().cpu().numpy(),
        observation_matrix=obs,
        reward_matrix=mdp.to_dense(bridged.reward).cpu().numpy(),
        horizon=bridged.episode_steps,
        initial_state_dist=(mdp.initial / mdp.initial.sum()).cpu().numpy(),
    )


# ---------------------------------------------------------------------------- policies, rollouts
class TabularPolicy:
    """A deterministic tabular policy for a Gymnasium loop.

    Args:
        actions: (S,) stationary actions, or (H, S) with ``actions[t, s]`` played at step t
            (e.g. an Algorithm 2 plan); steps ``t >= H`` replay the last row.
        num_states: the number of states (default ``actions.shape[-1]``).

    Example:
        ``obs, _ = env.reset(seed=0); obs, r, term, trunc, _ = env.step(policy.predict(obs, t))``
    """

    def __init__(self, actions: Any, *, num_states: int | None = None) -> None:
        a = (
            actions.detach().cpu().numpy()
            if isinstance(actions, torch.Tensor)
            else np.asarray(actions)
        )
        if a.ndim not in (1, 2) or a.size == 0 or a.dtype.kind not in "iu":
            raise ValueError(
                f"actions: expected integer actions of shape (S,) or (H, S), got {a.dtype} {a.shape}"
            )
        if num_states is not None and a.shape[-1] != num_states:
            raise ValueError(
                f"actions: expected {num_states} states in the last axis, got {a.shape}"
            )
        self.actions = a.astype(np.int64)

    @property
    def num_states(self) -> int:
        return self.actions.shape[-1]

    def predict(self, obs: Any, t: int = 0) -> int | np.ndarray:
        """The action for observation (state index) ``obs`` at step ``t`` (array for arrays)."""
        s = np.asarray(obs)
        if s.dtype.kind not in "iu" or (s.size and (s.min() < 0 or s.max() >= self.num_states)):
            raise ValueError(
                f"obs: expected state indices in [0, {self.num_states}), got {obs!r} "
                f"(for seals POMDPs wrap the env in seals.base_envs.ExposePOMDPStateWrapper)"
            )
        row = (
            self.actions
            if self.actions.ndim == 1
            else self.actions[min(int(t), len(self.actions) - 1)]
        )
        out = row[s]
        return int(out) if out.ndim == 0 else out

    __call__ = predict

    def as_imitation_policy(self) -> Callable[..., tuple[np.ndarray, tuple[np.ndarray]]]:
        """The policy as imitation / stable-baselines3 expect it for a vectorised environment.

        ``policy(obs, state, episode_start) -> (actions, state)`` with ``obs`` (n_envs,) state
        indices; the recurrent ``state`` is the tuple ``(t,)`` of each environment's time step
        (reset where ``episode_start`` is true), so (H, S) plans play their step ``t``. Use
        with ``imitation.data.rollout.generate_trajectories`` to record ``Trajectory`` objects.
        """

        def policy(obs, state=None, episode_start=None):
            s = np.asarray(obs).reshape(-1)
            t = np.zeros(len(s), dtype=np.int64) if state is None else np.array(state[0])
            if episode_start is not None:
                t[np.asarray(episode_start, dtype=bool).reshape(-1)] = 0
            acts = np.array([self.predict(int(si), int(ti)) for si, ti in zip(s, t)])
            return acts, (t + 1,)

        return policy


@dataclass(frozen=True)
class RolloutStats:
    """Returns of seeded ``env.step`` episodes: ``mean``, ``stderr`` (ddof 1) and (N,) ``returns``."""

    mean: float
    stderr: float
    returns: np.ndarray
    lengths: np.ndarray


def rollout(
    env: Any,
    policy: TabularPolicy | Callable[[Any, int], Any],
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
        policy: a :class:`TabularPolicy` or any callable ``(obs, t) -> action``.
        episodes: N >= 1.
        seed: the seed of the first reset.
        max_steps: an extra step limit (needed for environments without a ``TimeLimit``).
        discount: ``gamma`` of the return.
    """
    episodes = check_positive_int("episodes", episodes)
    if max_steps is None and getattr(getattr(env, "spec", None), "max_episode_steps", None) is None:
        raise ValueError("max_steps: the environment has no TimeLimit; pass max_steps=H")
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
