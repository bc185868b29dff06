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
mapped to states by ``state_of``. imitation's flat ``Transitions`` / ``TransitionsMinimal``
(:meth:`Demonstration.from_transitions`; ``from_trajectories`` routes them there) and occupancy
measures, ``(S, A)`` or ``(S,)`` (:meth:`Demonstration.from_occupancy`: majority by occupancy
mass, the mass kept as :attr:`Demonstration.weights`), are accepted too.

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
        weights: (n, A) float64 occupancy mass of each action at each demonstrated state
            (:meth:`from_occupancy`), or ``None``; :meth:`empirical_weights` returns it.
    """

    policy: np.ndarray
    states: np.ndarray
    counts: np.ndarray | None = None
    steps: np.ndarray | None = None
    episodes: int = 0
    weights: np.ndarray | None = None

    @classmethod
    def full(
        cls, mdp: StructuredMDP, policy: Sequence[int] | np.ndarray | torch.Tensor
    ) -> Demonstration:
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
                ``(observations, actions)`` pairs use :meth:`from_episodes`. A single
                ``Trajectory`` is one trajectory; an imitation ``Transitions`` batch goes to
                :meth:`from_transitions`; a float array (an occupancy) is refused with a pointer
                to :meth:`from_occupancy`.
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
        if _is_transitions(trajectories):  # imitation Transitions: one flat batch of steps
            return cls.from_transitions(
                mdp, trajectories, completion, reduce=reduce, state_of=state_of
            )
        if _is_trajectory(trajectories):  # one imitation Trajectory, not in a list
            trajectories = [trajectories]
        if isinstance(trajectories, np.ndarray | torch.Tensor) and (
            np.asarray(trajectories).dtype.kind == "f"
        ):
            raise ValueError(
                f"trajectories: got a float array of shape {tuple(trajectories.shape)}; an "
                f"occupancy measure ((S,) or (S, A)) is read by Demonstration.from_occupancy, "
                f"trajectories are integer (T, 2) rows of (state, action)"
            )
        if isinstance(trajectories, (str, bytes)) or not isinstance(trajectories, Iterable):
            raise TypeError(
                f"trajectories: expected an iterable of trajectories, got "
                f"{type(trajectories).__name__}"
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
        return cls._from_steps(mdp, steps, n_episodes, completion, reduce, "trajectories")

    @classmethod
    def _from_steps(
        cls,
        mdp: StructuredMDP,
        steps: np.ndarray,
        n_episodes: int,
        completion: str,
        reduce: str,
        name: str,
        *,
        keep_steps: bool = True,
    ) -> Demonstration:
        """Counts and reduces validated (m, 3) ``(t, state, action)`` rows."""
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
                    f"{name}: state {s} is demonstrated with actions {seen} "
                    f"(reduce='unanimous'); reduce='majority' keeps the most frequent one"
                )
        policy = _complete(mdp, states, actions, completion)
        return cls(
            policy,
            states.astype(np.int64),
            counts,
            steps.astype(np.int64) if keep_steps else None,
            n_episodes if keep_steps else 0,
        )

    @classmethod
    def from_transitions(
        cls,
        mdp: StructuredMDP,
        transitions: Any,
        completion: str = "nearest",
        *,
        reduce: str = "majority",
        state_of: Callable[[Any], int] | None = None,
    ) -> Demonstration:
        """imitation's ``Transitions`` / ``TransitionsMinimal`` (duck-typed), or a mapping.

        ``transitions.obs`` (N,) and ``transitions.acts`` (N,) are one flat batch of observed
        ``(state, action)`` steps, counted and reduced as in :meth:`from_trajectories`. With
        ``transitions.dones`` (N,) (``Transitions``) the rows are read in order as episodes, as
        ``imitation.data.rollout.flatten_trajectories`` writes them (a step after a done
        starts a new episode, the time step restarts at 0), so :attr:`steps`, :attr:`episodes`
        and :meth:`empirical_weights` are those of the episodes; a ``TransitionsMinimal``
        (no ``dones``) gives the counts only (no time steps: ``steps`` is ``None``). Shuffled
        transitions with ``dones`` still give the right counts, not the right time steps.

        Args:
            transitions: an object or mapping with ``obs`` and ``acts`` (and optional
                ``dones``).
            completion, reduce, state_of: as in :meth:`from_trajectories`.

        Raises:
            ValueError: naming the field (``transitions.obs``, ``transitions.acts``,
                ``transitions.dones``) for a missing field, a wrong shape or length, or an
                action invalid in its state.
        """
        if completion not in COMPLETIONS:
            raise ValueError(f"completion: expected one of {COMPLETIONS}, got {completion!r}")
        if reduce not in REDUCTIONS:
            raise ValueError(f"reduce: expected one of {REDUCTIONS}, got {reduce!r}")

        def field(key: str) -> Any:
            if isinstance(transitions, Mapping):
                return transitions.get(key)
            return getattr(transitions, key, None)

        obs, acts, dones = field("obs"), field("acts"), field("dones")
        for key, value in (("obs", obs), ("acts", acts)):
            if value is None:
                raise ValueError(
                    f"transitions.{key}: missing; expected an object or mapping with .obs (N,) "
                    f"and .acts (N,) (imitation Transitions / TransitionsMinimal), got "
                    f"{type(transitions).__name__}"
                )
        s = _int_column("transitions.obs", obs, state_of)
        a = _int_column("transitions.acts", acts, None)
        if len(s) != len(a):
            raise ValueError(
                f"transitions.obs: {len(s)} observations for {len(a)} actions in "
                f"transitions.acts; expected one observation per action"
            )
        if len(s) == 0:
            raise ValueError("transitions.obs: no (state, action) pair given")
        mdp.pair_index(s, a, name="transitions")
        if dones is None:
            steps = np.column_stack([np.zeros(len(s), np.int64), s, a])
            return cls._from_steps(
                mdp, steps, 0, completion, reduce, "transitions", keep_steps=False
            )
        d = np.asarray(dones.detach().cpu().numpy() if isinstance(dones, torch.Tensor) else dones)
        if d.shape != (len(s),) or d.dtype.kind not in "biu":
            raise ValueError(
                f"transitions.dones: expected ({len(s)},) booleans, got {d.dtype} {d.shape}"
            )
        d = d.astype(bool)
        episode = np.concatenate([[0], np.cumsum(d)[:-1]])  # a new episode after each done
        first = np.concatenate([[0], np.flatnonzero(np.diff(episode)) + 1])
        t = np.arange(len(s)) - np.repeat(first, np.diff(np.append(first, len(s))))
        steps = np.column_stack([t, s, a])
        return cls._from_steps(mdp, steps, int(episode[-1]) + 1, completion, reduce, "transitions")

    @classmethod
    def from_occupancy(
        cls,
        mdp: StructuredMDP,
        occupancy: Any,
        completion: str = "nearest",
        *,
        discount: float | None = None,
        min_mass: float = 0.0,
    ) -> Demonstration:
        """An expert occupancy measure: ``(S, A)`` state-action or ``(S,)`` state visitation.

        * ``(S, A)``, e.g. ``D[s] pi[s, a]`` summed over time: the demonstrated states are
          those with mass ``> min_mass``; each plays the action of largest mass (majority by
          occupancy mass, ties to the lowest index); the mass itself is kept
          (:attr:`weights`), so ``learn_mce_irl(..., state_weighting="empirical")`` weights
          every ``(s, a)`` by it (the exact MCE log-likelihood of an expert with that
          occupancy). Mass on an action invalid in the MDP is moved to the state's only
          valid action where it has one (a terminal or reduced state, where every action is
          that one), and refused elsewhere.
        * ``(S,)`` (imitation's ``mce_occupancy_measures`` ``Dcum``, ``MCEIRL``'s
          ``demo_state_om``): carries no actions; they are recovered as the state-action
          occupancy ``x >= 0`` that best satisfies the MDP's flow equations
          ``sum_a x(s, a) = d(s)`` and ``d(s') = mu0(s') + gamma sum_{s, a} x(s, a)
          T(s, a, s')`` (least total absolute residual, a linear programme solved with
          ``scipy.optimize.linprog``, with ``mu0 = mdp.initial``: give the occupancy from the
          MDP's own start distribution), then as above.
          Exact for a discounted stationary occupancy; for a finite-horizon one (imitation's,
          which counts the last step's states too) the residual is the mass of the last step.

        Args:
            mdp: the MDP whose states index the occupancy.
            occupancy: (S, A) or (S,) non-negative finite array (numpy or torch).
            completion: as in :meth:`from_trajectories`.
            discount: the ``gamma`` the occupancy was accumulated with (the ``(S,)`` form only;
                default ``mdp.discount``; imitation's default is 1).
            min_mass: states with at most this mass are not demonstrated.

        Raises:
            ValueError: naming ``occupancy`` for a wrong shape, a negative or non-finite
                entry, no mass at all, or mass on an invalid action of a state with several
                valid ones.
        """
        if completion not in COMPLETIONS:
            raise ValueError(f"completion: expected one of {COMPLETIONS}, got {completion!r}")
        occ = occupancy.detach().cpu().numpy() if isinstance(occupancy, torch.Tensor) else occupancy
        try:
            occ = np.asarray(occ, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(
                f"occupancy: expected a numeric (S, A) or (S,) array, got "
                f"{type(occupancy).__name__}"
            ) from None
        S, A = mdp.num_states, mdp.num_actions
        if occ.shape not in ((S, A), (S,)):
            raise ValueError(
                f"occupancy: expected shape ({S}, {A}) (state-action) or ({S},) (state), got "
                f"{occ.shape}"
            )
        if not np.all(np.isfinite(occ)) or occ.min() < 0:
            bad = np.argwhere(~np.isfinite(occ) | (occ < 0))[0]
            raise ValueError(
                f"occupancy: expected finite masses >= 0, got {occ[tuple(bad)]} at {tuple(bad)}"
            )
        if occ.ndim == 1:
            occ = _lift_state_occupancy(mdp, occ, discount)
        mask = mdp.action_mask().cpu().numpy()
        counts = mask.sum(1)
        only = mdp.pair_action[mdp.state_ptr[:-1]].cpu().numpy()
        stray = (occ > 0) & ~mask
        single = counts == 1
        if np.any(stray & ~single[:, None]):
            s_bad, a_bad = np.argwhere(stray & ~single[:, None])[0]
            raise ValueError(
                f"occupancy: mass {occ[s_bad, a_bad]:.6g} on action {a_bad} of state {s_bad}, "
                f"which is not valid there (valid: {np.flatnonzero(mask[s_bad]).tolist()})"
            )
        rows = np.flatnonzero(single)
        moved = np.where(mask[rows], 0.0, occ[rows]).sum(1)
        occ = np.where(mask, occ, 0.0)
        occ[rows, only[rows]] += moved
        mass = occ.sum(1)
        states = np.flatnonzero(mass > min_mass)
        if len(states) == 0:
            raise ValueError(
                f"occupancy: no state has mass above min_mass = {min_mass} (total {mass.sum()})"
            )
        actions = np.argmax(occ[states], axis=1)
        policy = _complete(mdp, states, actions, completion)
        return cls(policy, states.astype(np.int64), weights=occ[states].copy())

    @classmethod
    def from_episodes(
        cls, mdp: StructuredMDP, episodes: Iterable[Any], **options: Any
    ) -> Demonstration:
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

        A demonstration from an occupancy measure (:meth:`from_occupancy`) returns its mass
        ``w(s, a)`` as given (already accumulated over time; ``discount`` is not applied).

        Returns:
            ``(pairs, weights)``: (m,) pair indices and (m,) weights, or (H, m) with a horizon.

        Raises:
            ValueError: if the demonstration holds no observed steps (``Demonstration.full``,
                a ``TransitionsMinimal`` without ``dones``), or holds an occupancy and a
                ``horizon`` is asked for (it has no time index).
        """
        if self.weights is not None:
            if horizon is not None:
                raise ValueError(
                    "state_weighting: an occupancy demonstration has no time index; a "
                    f"finite-horizon MDP (horizon {horizon}) needs trajectories or transitions "
                    "with dones"
                )
            rows, cols = np.nonzero(self.weights > 0)
            occ_pairs = mdp.pair_index(self.states[rows], cols, name="weights")
            occ_w = torch.as_tensor(
                self.weights[rows, cols], dtype=torch.float64, device=mdp.device
            )
            return occ_pairs.to(mdp.device), occ_w
        if self.steps is None or self.episodes == 0:
            what = (
                "transitions without dones (no time steps)"
                if self.counts is not None
                else "a full policy"
            )
            raise ValueError(
                "state_weighting: 'empirical' needs observed trajectories "
                "(Demonstration.from_trajectories, from_transitions with dones) or an occupancy "
                f"(from_occupancy); this demonstration is {what}"
            )
        t, s, a = self.steps.T
        pairs = mdp.pair_index(s, a, name="steps").cpu().numpy()
        uniq, inv = np.unique(pairs, return_inverse=True)
        g = np.asarray(discount, dtype=np.float64) ** t / self.episodes
        if horizon is None:
            w: np.ndarray = np.bincount(inv, weights=g, minlength=len(uniq))  # float64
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


def _is_trajectory(x: Any) -> bool:
    """One imitation ``Trajectory`` (``.obs``, ``.acts`` and ``.terminal``), not a list of them."""
    return hasattr(x, "obs") and hasattr(x, "acts") and hasattr(x, "terminal")


def _is_transitions(x: Any) -> bool:
    """imitation ``Transitions`` / ``TransitionsMinimal``: ``.obs`` and ``.acts``, no
    ``.terminal`` (a ``Trajectory`` has one)."""
    return hasattr(x, "obs") and hasattr(x, "acts") and not hasattr(x, "terminal")


def _lift_state_occupancy(mdp: StructuredMDP, d: np.ndarray, discount: float | None) -> np.ndarray:
    """(S, A) state-action occupancy ``x >= 0`` closest (L1) to the flow equations of ``d``."""
    import scipy.sparse as sp
    from scipy.optimize import linprog

    gamma = mdp.discount if discount is None else float(discount)
    if not (np.isfinite(gamma) and 0.0 <= gamma <= 1.0):
        raise ValueError(f"discount: expected gamma in [0, 1], got {discount!r}")
    if d.sum() <= 0:
        raise ValueError("occupancy: no state has any mass")
    S, P = mdp.num_states, mdp.num_pairs
    ps = mdp.pair_state.cpu().numpy()
    T = sp.csr_matrix(
        (
            mdp.trans_prob.cpu().numpy(),
            (mdp.trans_pair.cpu().numpy(), mdp.trans_next.cpu().numpy()),
        ),
        shape=(P, S),
    )
    member = sp.csr_matrix((np.ones(P), (ps, np.arange(P))), shape=(S, P))
    eye = sp.identity(S, format="csr")
    # rows: sum_a x(s, a) = d(s);  gamma sum_p x(p) T(p, s') = d(s') - mu0(s'); slacks +-
    A_eq = sp.vstack(
        [
            sp.hstack([member, eye, -eye, sp.csr_matrix((S, 2 * S))]),
            sp.hstack([gamma * T.T, sp.csr_matrix((S, 2 * S)), eye, -eye]),
        ]
    ).tocsr()
    b_eq = np.concatenate([d, d - mdp.initial.cpu().numpy()])
    cost = np.concatenate([np.zeros(P), np.ones(4 * S)])
    res = linprog(cost, A_eq=A_eq, b_eq=b_eq, bounds=(0, None), method="highs")
    if res.status != 0:
        raise ValueError(f"occupancy: the flow equations could not be solved ({res.message})")
    out = np.zeros((S, mdp.num_actions))
    out[ps, mdp.pair_action.cpu().numpy()] = np.maximum(res.x[:P], 0.0)
    return out
