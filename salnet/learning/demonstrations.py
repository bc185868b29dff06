"""Expert demonstrations: a full policy, or state-action trajectories visiting only ``S^E``.

Paper section 3.5: "the demonstrations are given by state-action trajectories ... We denote the set
of states that appear in the demonstrations by ``S^E``". The likelihood (Eq. 5) needs a complete
deterministic policy; deviations are taken at the demonstrated states only, and the policy
elsewhere is completed by a fixed, parameter-free rule, so the objective stays smooth and concave:

* ``completion="nearest"`` (default): every undemonstrated state plays the action of the nearest
  demonstrated state in the structure graph (multi-source breadth-first search from ``S^E`` in
  increasing state order; the first demonstrated state to reach a state wins). If that action is
  not valid there, or no demonstrated state reaches it, the state plays its first valid action.
* ``completion="first"``: every undemonstrated state plays its first valid action.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from salnet.model.mdp import StructuredMDP

__all__ = ["COMPLETIONS", "Demonstration"]

COMPLETIONS = ("nearest", "first")


@dataclass(frozen=True)
class Demonstration:
    """A demonstrated deterministic policy and the states ``S^E`` at which it was observed.

    Attributes:
        policy: (S,) int64 actions, complete (undemonstrated states filled by the completion rule).
        states: (n,) sorted int64 demonstrated states; deviations are taken there.
    """

    policy: np.ndarray
    states: np.ndarray

    @classmethod
    def full(cls, mdp: StructuredMDP, policy: Sequence[int] | np.ndarray) -> Demonstration:
        """The whole expert policy ``pi^E`` is known: ``S^E = S``."""
        pol = np.asarray(policy)
        mdp.policy_pairs(pol)  # validates shape and actions
        return cls(pol.astype(np.int64), np.arange(mdp.num_states))

    @classmethod
    def from_trajectories(
        cls,
        mdp: StructuredMDP,
        trajectories: Iterable[Sequence[Sequence[int]] | np.ndarray],
        completion: str = "nearest",
    ) -> Demonstration:
        """Builds a demonstration from trajectories of ``(state, action)`` pairs.

        Args:
            trajectories: each an (T, 2) array-like of (state, action) rows.
            completion: ``"nearest"`` or ``"first"`` (see the module docstring).

        Raises:
            ValueError: a row is not a (state, action) pair, an action is invalid in its state,
                or one state is demonstrated with two different actions (a deterministic policy
                cannot explain that: pass the trajectories as separate demonstrations).
        """
        if completion not in COMPLETIONS:
            raise ValueError(f"completion: expected one of {COMPLETIONS}, got {completion!r}")
        seen: dict[int, int] = {}
        for i, traj in enumerate(trajectories):
            arr = np.asarray(traj)
            if arr.ndim != 2 or arr.shape[1] != 2 or arr.dtype.kind not in "iu":
                raise ValueError(
                    f"trajectories[{i}]: expected integer (T, 2) rows of (state, action), got "
                    f"{arr.dtype} {arr.shape}"
                )
            mdp.pair_index(arr[:, 0], arr[:, 1], name=f"trajectories[{i}]")
            for s, a in arr:
                if seen.setdefault(int(s), int(a)) != int(a):
                    raise ValueError(
                        f"trajectories[{i}]: state {s} is demonstrated with actions {seen[int(s)]} "
                        f"and {a}; a deterministic policy plays one action per state (pass the "
                        f"trajectories as separate demonstrations)"
                    )
        if not seen:
            raise ValueError("trajectories: no (state, action) pair given")
        states = np.array(sorted(seen), dtype=np.int64)
        actions = np.array([seen[s] for s in states], dtype=np.int64)
        return cls(_complete(mdp, states, actions, completion), states)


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
