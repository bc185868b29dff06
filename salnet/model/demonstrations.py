"""Expert demonstrations: a full policy, or observed trajectories visiting only ``S^E``.

Paper section 3.5: "the demonstrations are given by state-action trajectories ... We denote the set
of states that appear in the demonstrations by ``S^E``". The likelihood (Eq. 5) needs a complete
deterministic policy; deviations are taken at the demonstrated states only, and the policy
elsewhere is completed by a fixed, parameter-free rule, so the objective stays smooth and concave:

* ``completion="nearest"`` (default): every undemonstrated state plays the action of the nearest
  demonstrated state in the structure graph (multi-source breadth-first search from ``S^E`` in
  increasing state order; the first demonstrated state to reach a state wins). If that action is
  not valid there, or no demonstrated state reaches it, the state plays its first valid action.
* ``completion="first"``: every undemonstrated state plays its first valid action.

**Trajectories as users have them** (:meth:`Demonstration.from_trajectories`): ``(T, 2)`` rows of
``(state, action)``; Gymnasium-style episodes, ``(observations, actions)`` pairs or mappings with
``observations``/``obs`` and ``actions``/``acts`` (``T + 1`` observations and ``T`` actions: the
last observation, where the episode ended or was cut, has no action; optional ``infos`` /
``terminal`` are accepted and not needed); and imitation's ``Trajectory`` objects (anything with
``.obs`` and ``.acts``, duck-typed: imitation is not imported). Non-integer observations are
mapped to states by ``state_of``.

**Noisy or stochastic experts** (a slippery environment's expert is deterministic, but an
epsilon-greedy one, or several experts, are not): the observed actions are counted per state,
``n(s, a)``, and reduced to one action per state by ``reduce="majority"`` (default): the most
frequent action, ties to the lowest action index. Justification: if the expert plays ``pi(s)``
with probability ``1 - eps`` and every other action with probability ``eps / (A_s - 1)``, any
``eps < (A_s - 1) / A_s`` (noise that does not dominate), the likelihood of the counts is
``prod_s (1 - eps)^{n(s, pi(s))} (eps / (A_s - 1))^{n(s) - n(s, pi(s))}``, maximised state by
state by the majority action: majority vote is the maximum-likelihood deterministic policy.
``reduce="unanimous"`` refuses conflicting actions instead (a check, not a default). The counts
themselves are kept (:attr:`Demonstration.counts`, :attr:`Demonstration.steps`), and
:meth:`Demonstration.empirical_weights` turns them into the empirical discounted state-action
visitation ``(1 / N) sum_i sum_t gamma^t [s_t = s, a_t = a]`` over the N episodes: the Monte
Carlo estimate of the expert occupancy that ``learn_mce_irl(..., state_weighting="empirical")``
uses, so there the noisy actions enter the likelihood with their own counts (its objective
``sum n(s, a) log pi_theta(a | s)`` is the exact log-likelihood of the observed actions).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from salnet.model.mdp import StructuredMDP, _to_index

__all__ = ["COMPLETIONS", "REDUCTIONS", "Demonstration"]

COMPLETIONS = ("nearest", "first")
REDUCTIONS = ("majority", "unanimous")


@dataclass(frozen=True, eq=False)
class Demonstration:
    """A demonstrated deterministic policy and the states ``S^E`` at which it was observed.

    Attributes:
        policy: (S,) int64 actions, complete (undemonstrated states filled by the completion rule).
        states: (n,) sorted int64 demonstrated states; deviations are taken there.
        counts: (n, A) int64 number of times each action was observed at each demonstrated
            state, or ``None`` (a full policy given as such).
        steps: (m, 3) int64 rows ``(t, state, action)`` of every observed step (``t`` the time
            step within its episode), or ``None``.
        episodes: number of observed episodes (trajectories) behind ``steps``.
    """

    policy: np.ndarray
    states: np.ndarray
    counts: np.ndarray | None = None
    steps: np.ndarray | None = None
    episodes: int = 0

    @classmethod
    def full(cls, mdp: StructuredMDP, policy: Sequence[int] | np.ndarray) -> Demonstration:
        """The whole expert policy ``pi^E`` is known: ``S^E = S``."""
        if isinstance(policy, torch.Tensor):
            policy = policy.detach().cpu().numpy()
        pol = np.asarray(policy)
        mdp.policy_pairs(pol)  # validates shape and actions
        return cls(pol.astype(np.int64), np.arange(mdp.num_states))

    @classmethod
    def from_trajectories(
        cls,
        mdp: StructuredMDP,
        trajectories: Iterable[Any],
        completion: str = "nearest",
        *,
        reduce: str = "majority",
        state_of: Callable[[Any], int] | None = None,
        _episodes: bool = False,
    ) -> Demonstration:
        """Builds a demonstration from observed trajectories (see the module docstring).

        Args:
            trajectories: each one of: an (T, 2) array-like of (state, action) rows; a mapping
                with ``observations``/``obs`` (T + 1 or T) and ``actions``/``acts`` (T); an
                object with ``.obs`` and ``.acts`` (imitation's ``Trajectory``). For
                ``(observations, actions)`` pairs use :meth:`from_episodes`.
            completion: ``"nearest"`` or ``"first"``.
            reduce: ``"majority"`` (most frequent action per state, ties to the lowest index)
                or ``"unanimous"`` (refuse a state demonstrated with two actions).
            state_of: maps one observation to its state index, for non-integer observations
                (e.g. a seals POMDP's observation vectors).

        Raises:
            ValueError: a trajectory of the wrong shape, observations and actions of
                inconsistent lengths, an action invalid in its state, no step at all, or
                (``reduce="unanimous"`` only) a state demonstrated with two actions.
        """
        if completion not in COMPLETIONS:
            raise ValueError(f"completion: expected one of {COMPLETIONS}, got {completion!r}")
        if reduce not in REDUCTIONS:
            raise ValueError(f"reduce: expected one of {REDUCTIONS}, got {reduce!r}")
        if state_of is not None and not callable(state_of):
            raise TypeError(
                f"state_of: expected a callable obs -> state, got {type(state_of).__name__}"
            )
        if isinstance(trajectories, (str, bytes)) or not isinstance(trajectories, Iterable):
            raise TypeError(
                f"trajectories: expected an iterable of trajectories, got {type(trajectories).__name__}"
            )
        rows, n_episodes = [], 0
        for i, traj in enumerate(trajectories):
            arr = _steps(i, traj, state_of, _episodes)
            mdp.pair_index(arr[:, 0], arr[:, 1], name=f"trajectories[{i}]")
            rows.append(np.column_stack([np.arange(len(arr)), arr]))
            n_episodes += 1
        steps = np.concatenate(rows) if rows else np.zeros((0, 3), np.int64)
        if len(steps) == 0:
            raise ValueError("trajectories: no (state, action) pair given")
        A = mdp.num_actions
        states, inverse = np.unique(steps[:, 1], return_inverse=True)
        counts = np.zeros((len(states), A), dtype=np.int64)
        np.add.at(counts, (inverse, steps[:, 2]), 1)
        actions = np.argmax(counts, axis=1)  # ties to the lowest action index
        if reduce == "unanimous":
            multi = np.nonzero((counts > 0).sum(1) > 1)[0]
            if len(multi):
                s = int(states[multi[0]])
                seen = np.nonzero(counts[multi[0]])[0].tolist()
                raise ValueError(
                    f"trajectories: state {s} is demonstrated with actions {seen} "
                    f"(reduce='unanimous'); reduce='majority' keeps the most frequent one"
                )
        policy = _complete(mdp, states, actions, completion)
        return cls(policy, states.astype(np.int64), counts, steps.astype(np.int64), n_episodes)

    @classmethod
    def from_episodes(cls, mdp: StructuredMDP, episodes: Iterable[Any], **options) -> Demonstration:
        """Gymnasium-style episodes: each an ``(observations, actions)`` pair (T + 1 or T
        observations, T actions), a mapping or an imitation ``Trajectory``.

        ``options`` (``completion``, ``reduce``, ``state_of``) and errors as in
        :meth:`from_trajectories`.
        """
        return cls.from_trajectories(mdp, episodes, _episodes=True, **options)

    def empirical_weights(
        self, mdp: StructuredMDP, discount: float, horizon: int | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Empirical discounted state-action visitation of the observed steps.

        ``w(s, a) = (1 / N) sum_i sum_t gamma^t [s_t = s, a_t = a]`` over the N episodes
        (finite horizon ``H``: one row per time step, ``w_t = (1 / N) gamma^t n_t(s, a)``,
        steps with ``t >= H`` dropped).

        Returns:
            ``(pairs, weights)``: (m,) pair indices and (m,) weights, or (H, m) with a horizon.

        Raises:
            ValueError: if the demonstration holds no observed steps (``Demonstration.full``).
        """
        if self.steps is None or self.episodes == 0:
            raise ValueError(
                "state_weighting: 'empirical' needs observed trajectories "
                "(Demonstration.from_trajectories); this demonstration is a full policy"
            )
        t, s, a = self.steps.T
        pairs = mdp.pair_index(s, a, name="steps").cpu().numpy()
        uniq, inv = np.unique(pairs, return_inverse=True)
        g = np.asarray(discount, dtype=np.float64) ** t / self.episodes
        if horizon is None:
            w = np.bincount(inv, weights=g, minlength=len(uniq))
        else:
            keep = t < horizon
            w = np.zeros((horizon, len(uniq)))
            np.add.at(w, (t[keep], inv[keep]), g[keep])
        dev = mdp.device
        return (
            torch.as_tensor(uniq, dtype=torch.long, device=dev),
            torch.as_tensor(w, dtype=torch.float64, device=dev),
        )


def _int_column(name: str, value: Any, state_of: Callable[[Any], int] | None) -> np.ndarray:
    if state_of is not None:
        try:
            value = [state_of(o) for o in value]
        except (TypeError, ValueError, KeyError, IndexError) as exc:
            raise ValueError(f"{name}: state_of failed on an observation ({exc})") from None
    hint = "; pass state_of=obs -> state for non-integer observations" if "obs" in name else ""
    try:
        arr = _to_index(name, value)
    except ValueError as exc:
        raise ValueError(f"{exc}{hint}") from None
    if arr.ndim == 2 and arr.shape[1] == 1:
        arr = arr[:, 0]
    if arr.ndim != 1:
        raise ValueError(f"{name}: expected a (T,) integer sequence, got shape {arr.shape}{hint}")
    return arr


def _steps(i: int, traj: Any, state_of: Callable[[Any], int] | None, episode: bool) -> np.ndarray:
    """(T, 2) int64 (state, action) rows of one trajectory in any accepted layout."""
    obs = acts = None
    if hasattr(traj, "obs") and hasattr(traj, "acts"):  # imitation.data.types.Trajectory
        obs, acts = traj.obs, traj.acts
    elif isinstance(traj, Mapping):
        obs = traj.get("observations", traj.get("obs"))
        acts = traj.get("actions", traj.get("acts"))
        if obs is None or acts is None:
            raise ValueError(
                f"trajectories[{i}]: a mapping needs 'observations' (or 'obs') and 'actions' "
                f"(or 'acts'), got keys {sorted(map(str, traj))}"
            )
    elif episode:
        try:
            obs, acts = traj
        except (TypeError, ValueError):
            raise ValueError(
                f"episodes[{i}]: expected an (observations, actions) pair, a mapping or an "
                f"object with .obs and .acts, got {type(traj).__name__}"
            ) from None
    if obs is None:
        try:
            arr = _to_index(f"trajectories[{i}]", traj)
        except ValueError as exc:
            raise ValueError(f"{exc}; expected integer (T, 2) rows of (state, action)") from None
        if arr.ndim != 2 or arr.shape[1] != 2:
            raise ValueError(
                f"trajectories[{i}]: expected integer (T, 2) rows of (state, action), an "
                f"(observations, actions) episode or an object with .obs and .acts, got "
                f"shape {arr.shape}"
            )
        if state_of is not None:
            raise ValueError(
                f"trajectories[{i}]: state_of applies to observations, not (T, 2) rows"
            )
        return arr
    s = _int_column(f"trajectories[{i}].observations", obs, state_of)
    a = _int_column(f"trajectories[{i}].actions", acts, None)
    if len(s) not in (len(a), len(a) + 1):
        raise ValueError(
            f"trajectories[{i}]: {len(s)} observations for {len(a)} actions; expected T + 1 "
            f"observations (Gymnasium / imitation) or T"
        )
    return np.column_stack([s[: len(a)], a])


def _complete(mdp: StructuredMDP, states: np.ndarray, actions: np.ndarray, rule: str) -> np.ndarray:
    S = mdp.num_states
    ptr = mdp.state_ptr.cpu().numpy()
    pair_action = mdp.pair_action.cpu().numpy()
    policy = pair_action[ptr[:-1]].copy()  # first valid action
    policy[states] = actions
    if rule == "first" or mdp.num_edges == 0:
        return policy
    e = mdp.edges.cpu().numpy()
    adj: list[list[int]] = [[] for _ in range(S)]
    for i, j in e:
        adj[i].append(int(j))
        adj[j].append(int(i))
    source = np.full(S, -1, dtype=np.int64)
    source[states] = actions
    queue = deque(int(s) for s in states)
    while queue:
        s = queue.popleft()
        for t in adj[s]:
            if source[t] < 0:
                source[t] = source[s]
                queue.append(t)
    keys = mdp.pair_keys.cpu().numpy()
    reached = np.nonzero(source >= 0)[0]
    key = reached * mdp.num_actions + source[reached]
    pos = np.searchsorted(keys, key).clip(max=len(keys) - 1)
    valid = keys[pos] == key
    policy[reached[valid]] = source[reached[valid]]
    return policy
