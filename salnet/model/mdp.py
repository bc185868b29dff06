"""Structured MDPs: an MDP\\R plus an undirected structure graph over its states.

A structured MDP is the tuple ``(S, E, A, T, mu0, gamma)`` of Boularias, Kroemer & Peters
(2012), section 3.2 and Algorithm 1. This module stores it in one layout used everywhere:

* **State-action pairs** ("pairs") are the rows of every per-action array. Pairs are sorted by
  state, then action; the pairs of state ``s`` are ``state_ptr[s]:state_ptr[s + 1]``. A state may
  have any non-empty subset of the actions ``0..A-1`` (a valid-action mask), so nothing ever
  materialises a dense ``S x A x S`` tensor: the grasp MDP has ~2e4 states with 2 to ~2000
  actions each.
* **Transitions** ``T[s, a, s']`` are stored sparsely as COO triplets over pairs:
  ``trans_pair[i], trans_next[i], trans_prob[i]``; each pair's probabilities sum to 1.
* **Features** ``phi[s, a, k]`` are stored per pair, ``features[p, k]``.
* **Edges** ``edges[e] = (i, j)`` with ``i < j``, each undirected edge once, with edge features
  ``edge_features[e, l]`` (default: a single constant feature 1).

Objectives: the infinite-horizon discounted return (``horizon=None``, ``0 <= gamma < 1``), or a
finite-horizon episodic return ``sum_{t<H} gamma^t R(s_t, a_t)`` (``horizon=H``, ``gamma`` in
``[0, 1]``), used for layered MDPs such as reach -> preshape -> grasp.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, cast

import networkx as nx
import numpy as np
import scipy.sparse as sp
import torch
from numpy.typing import DTypeLike
from scipy.sparse.csgraph import connected_components

logger = logging.getLogger(__name__)

ArrayLike = np.ndarray | torch.Tensor | Sequence[Any]
_PROB_ATOL = 1e-6

__all__ = ["StructuredMDP", "weakly_connected_components"]


def _to_numpy(
    name: str, value: ArrayLike, dtype: DTypeLike = np.float64, *, finite: bool = True
) -> np.ndarray:
    if isinstance(value, torch.Tensor):
        if value.is_sparse:
            value = value.to_dense()
        value = value.detach().cpu().numpy()
    if np.iscomplexobj(value):
        raise ValueError(f"{name}: expected real numbers, got a complex array")
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise ValueError(
            f"{name}: could not convert to a {np.dtype(dtype).name} array ({exc})"
        ) from None
    if finite and arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(
            f"{name}: contains NaN or inf at index {tuple(int(i) for i in bad)} "
            f"(value {arr[tuple(bad)]}); all entries must be finite"
        )
    return arr


def _real(name: str, value: Any) -> float:
    """A real scalar (Python/numpy number or 0-d real array/tensor) as float, else ValueError."""
    arr = value.detach().cpu().numpy() if isinstance(value, torch.Tensor) else value
    if isinstance(arr, np.ndarray):
        if arr.shape != () or arr.dtype.kind not in "iuf":
            raise ValueError(
                f"{name}: expected a real number, got an array {arr.dtype} {arr.shape}"
            )
        arr = arr.item()
    if isinstance(arr, bool) or not isinstance(arr, (int, float, np.integer, np.floating)):
        # one error type for every bad field value, as everywhere in this module
        raise ValueError(f"{name}: expected a real number, got {value!r}")  # noqa: TRY004
    return float(arr)


def _count(name: str, value: Any) -> int:
    """A positive integer (integral floats accepted), else ValueError naming ``name``."""
    x = _real(name, value)
    if not np.isfinite(x) or x != int(x) or x < 1:
        raise ValueError(f"{name}: expected an integer >= 1, got {value!r}")
    return int(x)


def _raw(value: ArrayLike) -> np.ndarray:
    """A numpy view of a tensor or array-like, dtype untouched."""
    if isinstance(value, torch.Tensor):
        return value.detach().cpu().numpy()
    return np.asarray(value)


def _as_long_tensor(value: ArrayLike) -> torch.Tensor:
    return value if isinstance(value, torch.Tensor) else torch.as_tensor(np.asarray(value))


def _to_index(name: str, value: ArrayLike) -> np.ndarray:
    if isinstance(value, torch.Tensor):
        value = value.detach().cpu().numpy()
    try:
        arr = np.asarray(value)
    except ValueError as exc:  # ragged nested lists
        raise ValueError(f"{name}: expected a rectangular integer array ({exc})") from None
    if arr.dtype.kind not in "iub" and (arr.size or arr.dtype.kind not in "f"):
        if (
            arr.dtype.kind == "f"
            and np.all(np.isfinite(arr))
            and np.all(arr == np.round(arr))
            and np.all(np.abs(arr) < 2.0**62)
        ):
            arr = arr.astype(np.int64)
        else:
            raise ValueError(f"{name}: expected integer indices, got dtype {arr.dtype}")
    if arr.dtype.kind == "u" and arr.size and arr.max() >= 2**63:
        raise ValueError(f"{name}: index {arr.max()} is out of the int64 range")
    return arr.astype(np.int64)


def _pair_transitions(
    transitions: sp.spmatrix | ArrayLike, P: int, S: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """COO triplets ``(pair, next_state, prob)`` from per-pair transitions.

    ``transitions`` is a scipy sparse or dense (P, S) matrix of next-state distributions, or an
    integer (P,) array of deterministic next states.
    """
    if sp.issparse(transitions):
        coo = sp.coo_matrix(transitions)
        if coo.shape != (P, S):
            raise ValueError(f"transitions: expected sparse shape ({P}, {S}), got {coo.shape}")
        return (
            coo.row.astype(np.int64),
            coo.col.astype(np.int64),
            _to_numpy("transitions", coo.data),
        )
    raw = _raw(transitions)
    if raw.ndim == 1 and raw.dtype.kind in "iu":
        if raw.shape != (P,):
            raise ValueError(
                f"transitions: deterministic next states must have shape ({P},), got {raw.shape}"
            )
        return np.arange(P), raw.astype(np.int64), np.ones(P)
    dense = _to_numpy("transitions", raw)
    if dense.shape != (P, S):
        raise ValueError(f"transitions: expected shape ({P}, {S}), got {dense.shape}")
    tp, tn = np.nonzero(dense)
    return tp, tn, dense[tp, tn]


@dataclass(frozen=True)
class _Layers:
    """Time step of each state in a layered finite-horizon MDP (``-1``: never reached)."""

    time: np.ndarray


class StructuredMDP:
    """A tabular structured MDP (paper section 3.2), stored over state-action pairs.

    Args:
        transitions: either a dense array ``T[s, a, s']`` of shape (S, A, S); a torch sparse COO
            tensor of that shape; or an integer array of shape (S, A) of deterministic next-state
            indices. Entries for invalid actions (see ``action_mask``) are ignored.
        features: state-action features ``phi[s, a, k]``, shape (S, A, K).
        edges: structure graph, integer array of shape (E, 2); each undirected edge once, no
            self-loops. May be empty (shape (0, 2)).
        initial: initial state distribution ``mu0``, shape (S,), non-negative. It is a
            probability distribution unless ``initial_scale`` says otherwise.
        discount: ``gamma``; in [0, 1) for the discounted objective, [0, 1] with a horizon.
        edge_features: ``psi[e, l]``, shape (E, L); default a single constant feature 1.
        action_mask: boolean (S, A), ``True`` where the action is valid; default all valid.
            Every state needs at least one valid action.
        horizon: ``None`` for the infinite-horizon discounted objective, or ``H >= 1`` for the
            finite-horizon return ``sum_{t<H} gamma^t R(s_t, a_t)``.
        initial_scale: total mass of ``initial``. The paper's gridworld puts ``mu0 = 1`` on every
            state, i.e. ``initial_scale = S``. Default 1 (a distribution).

    Raises:
        ValueError: naming the offending field, the shape or value found and what was expected.

    Use :meth:`from_pairs` to build large MDPs with per-state action sets directly, and
    :meth:`from_graph` to take the structure from a networkx graph.
    """

    def __init__(
        self,
        transitions: ArrayLike,
        features: ArrayLike,
        edges: ArrayLike,
        initial: ArrayLike,
        discount: float,
        edge_features: ArrayLike | None = None,
        *,
        action_mask: ArrayLike | None = None,
        horizon: int | None = None,
        initial_scale: float = 1.0,
    ) -> None:
        phi = _to_numpy("features", features)
        if phi.ndim != 3:
            raise ValueError(f"features: expected shape (S, A, K), got {phi.shape}")
        S, A, _ = phi.shape
        if action_mask is None:
            mask = np.ones((S, A), dtype=bool)
        else:
            mask = _raw(action_mask)
            if mask.shape != (S, A) or mask.dtype != bool:
                raise ValueError(
                    f"action_mask: expected a bool array of shape ({S}, {A}), "
                    f"got {mask.dtype} {mask.shape}"
                )
        pair_state, pair_action = np.nonzero(mask)
        p_of = -np.ones((S, A), dtype=np.int64)
        p_of[pair_state, pair_action] = np.arange(len(pair_state))

        P = len(pair_state)
        # Reduce every accepted layout to one per pair, then share from_pairs' conversion.
        if isinstance(transitions, torch.Tensor) and transitions.is_sparse:
            t = transitions.coalesce()
            if tuple(t.shape) != (S, A, S):
                raise ValueError(
                    f"transitions: expected sparse shape ({S}, {A}, {S}), got {tuple(t.shape)}"
                )
            idx = t.indices().cpu().numpy()
            p = p_of[idx[0], idx[1]]
            keep = p >= 0
            per_pair = sp.coo_matrix(
                (_to_numpy("transitions", t.values())[keep], (p[keep], idx[2][keep])), shape=(P, S)
            )
        else:
            raw = _raw(transitions)
            if raw.ndim == 2 and raw.dtype.kind in "iu":
                if raw.shape != (S, A):
                    raise ValueError(
                        f"transitions: deterministic next states must have shape ({S}, {A}), "
                        f"got {raw.shape}"
                    )
            else:
                raw = _to_numpy("transitions", raw)
                if raw.shape != (S, A, S):
                    raise ValueError(
                        f"transitions: expected shape (S, A, S) = ({S}, {A}, {S}) to match "
                        f"features (S, A, K) = {phi.shape}, got {raw.shape}"
                    )
            per_pair = raw[pair_state, pair_action]  # (P,) next states or (P, S) rows
        tp, tn, tv = _pair_transitions(per_pair, P, S)
        self._build(
            pair_state=pair_state,
            pair_action=pair_action,
            num_states=S,
            num_actions=A,
            trans_pair=tp,
            trans_next=tn,
            trans_prob=tv,
            features=phi[pair_state, pair_action],
            edges=edges,
            edge_features=edge_features,
            initial=initial,
            discount=discount,
            horizon=horizon,
            initial_scale=initial_scale,
        )

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_pairs(
        cls,
        pair_state: ArrayLike,
        pair_action: ArrayLike,
        transitions: ArrayLike | sp.spmatrix,
        features: ArrayLike,
        edges: ArrayLike,
        initial: ArrayLike,
        discount: float,
        edge_features: ArrayLike | None = None,
        *,
        num_states: int | None = None,
        num_actions: int | None = None,
        horizon: int | None = None,
        initial_scale: float = 1.0,
    ) -> StructuredMDP:
        """Builds an MDP from its state-action pairs, without any dense ``S x A`` array.

        Args:
            pair_state: (P,) state of each pair.
            pair_action: (P,) action of each pair; (state, action) pairs must be unique.
            transitions: a scipy sparse matrix or dense array of shape (P, S) with row ``p`` the
                next-state distribution of pair ``p``, or an integer array (P,) of deterministic
                next states.
            features: (P, K) features of each pair.
            num_states: S (default ``max(pair_state) + 1``).
            num_actions: A (default ``max(pair_action) + 1``).
            Other arguments as in the constructor.

        Returns:
            The MDP; its pairs are re-sorted by (state, action) if given in another order.
        """
        ps = _to_index("pair_state", pair_state)
        pa = _to_index("pair_action", pair_action)
        if ps.ndim != 1 or pa.shape != ps.shape:
            raise ValueError(
                f"pair_state/pair_action: expected two (P,) arrays, got {ps.shape} and {pa.shape}"
            )
        P = len(ps)
        if P == 0:
            raise ValueError("pair_state: expected at least one state-action pair, got none")
        S = int(ps.max()) + 1 if num_states is None else _count("num_states", num_states)
        A = int(pa.max()) + 1 if num_actions is None else _count("num_actions", num_actions)
        if S > P:
            raise ValueError(
                f"num_states: {S} states cannot all have a valid action with {P} pairs "
                f"(every state needs one)"
            )
        if A > 2**62 // max(S, 1):
            raise ValueError(f"num_actions: {A} x {S} states overflows the int64 pair keys")
        if P and (ps.min() < 0 or ps.max() >= S):
            raise ValueError(
                f"pair_state: values must lie in [0, {S}), got [{ps.min()}, {ps.max()}]"
            )
        if P and (pa.min() < 0 or pa.max() >= A):
            raise ValueError(
                f"pair_action: values must lie in [0, {A}), got [{pa.min()}, {pa.max()}]"
            )
        phi = _to_numpy("features", features)
        if phi.ndim != 2 or phi.shape[0] != P:
            raise ValueError(f"features: expected shape (P, K) = ({P}, K), got {phi.shape}")
        tp, tn, tv = _pair_transitions(transitions, P, S)
        order = np.lexsort((pa, ps))
        inverse = np.empty(P, dtype=np.int64)
        inverse[order] = np.arange(P)
        obj = cls.__new__(cls)
        cls._build(
            obj,
            pair_state=ps[order],
            pair_action=pa[order],
            num_states=S,
            num_actions=A,
            trans_pair=inverse[tp],
            trans_next=tn,
            trans_prob=tv,
            features=phi[order],
            edges=edges,
            edge_features=edge_features,
            initial=initial,
            discount=discount,
            horizon=horizon,
            initial_scale=initial_scale,
        )
        return obj

    @classmethod
    def from_graph(
        cls,
        transitions: ArrayLike,
        features: ArrayLike,
        graph: nx.Graph,
        initial: ArrayLike,
        discount: float,
        edge_feature_keys: Sequence[str] | None = None,
        **kwargs: Any,
    ) -> StructuredMDP:
        """Builds an MDP whose structure graph is a networkx graph over nodes ``0..S-1``.

        Args:
            graph: undirected graph whose nodes are the integer states.
            edge_feature_keys: edge attributes to use as ``psi`` (default: constant 1).
            Other arguments as in the constructor.
        """
        if graph.is_directed():
            raise ValueError("graph: expected an undirected networkx graph, got a directed one")
        bad = [n for n in graph.nodes if not isinstance(n, (int, np.integer))]
        if bad:
            raise ValueError(f"graph: nodes must be integer state indices, got {bad[0]!r}")
        elist = [(min(u, v), max(u, v), d) for u, v, d in graph.edges(data=True)]
        edges = np.array([[u, v] for u, v, _ in elist], dtype=np.int64).reshape(-1, 2)
        psi = None
        if edge_feature_keys:
            try:
                psi = np.array([[d[k] for k in edge_feature_keys] for _, _, d in elist], float)
            except KeyError as exc:
                raise ValueError(f"graph: edge attribute {exc} missing on some edge") from None
            psi = psi.reshape(len(elist), len(edge_feature_keys))
        return cls(transitions, features, edges, initial, discount, psi, **kwargs)

    def _build(
        self,
        *,
        pair_state: np.ndarray,
        pair_action: np.ndarray,
        num_states: int,
        num_actions: int,
        trans_pair: np.ndarray,
        trans_next: np.ndarray,
        trans_prob: np.ndarray,
        features: np.ndarray,
        edges: ArrayLike,
        edge_features: ArrayLike | None,
        initial: ArrayLike,
        discount: float,
        horizon: int | None,
        initial_scale: float,
    ) -> None:
        S, A, P = num_states, num_actions, len(pair_state)
        keys, counts = _checked_pairs(pair_state, pair_action, S, A)
        trans_pair, trans_next, trans_prob = _checked_transitions(
            pair_state, pair_action, trans_pair, trans_next, trans_prob, S
        )
        order = np.lexsort((trans_next, trans_pair))
        if features.ndim != 2 or features.shape[0] != P:
            raise ValueError(f"features: expected {P} rows (one per pair), got {features.shape}")
        canon = _checked_edges(edges, S)
        psi = _checked_edge_features(edge_features, len(canon))
        mu0 = _checked_initial(initial, S, initial_scale)
        gamma, horizon = _checked_objective(discount, horizon)

        self.num_states, self.num_actions, self.num_pairs = S, A, P
        self.discount, self.horizon = gamma, horizon
        self.pair_state = torch.as_tensor(pair_state, dtype=torch.long)
        self.pair_action = torch.as_tensor(pair_action, dtype=torch.long)
        self.state_ptr = torch.as_tensor(np.concatenate([[0], np.cumsum(counts)]), dtype=torch.long)
        self.pair_keys = torch.as_tensor(keys, dtype=torch.long)
        self.trans_pair = torch.as_tensor(trans_pair[order], dtype=torch.long)
        self.trans_next = torch.as_tensor(trans_next[order], dtype=torch.long)
        self.trans_prob = torch.as_tensor(trans_prob[order], dtype=torch.float64)
        self.features = torch.as_tensor(features, dtype=torch.float64)
        self.edges = torch.as_tensor(canon, dtype=torch.long)
        self.edge_features = torch.as_tensor(psi, dtype=torch.float64)
        self.initial = torch.as_tensor(mu0, dtype=torch.float64)
        self._layers: _Layers | None = None

    # ------------------------------------------------------------------ properties
    @property
    def device(self) -> torch.device:
        return self.features.device

    @property
    def num_features(self) -> int:
        return self.features.shape[1]

    @property
    def num_edges(self) -> int:
        return self.edges.shape[0]

    @property
    def num_edge_features(self) -> int:
        return self.edge_features.shape[1]

    @property
    def num_valid_actions(self) -> torch.Tensor:
        """(S,) number of valid actions per state."""
        return self.state_ptr[1:] - self.state_ptr[:-1]

    def __repr__(self) -> str:
        obj = f"horizon={self.horizon}" if self.horizon else "discounted"
        return (
            f"StructuredMDP(S={self.num_states}, A={self.num_actions}, pairs={self.num_pairs}, "
            f"K={self.num_features}, E={self.num_edges}, L={self.num_edge_features}, "
            f"gamma={self.discount}, {obj})"
        )

    def __getstate__(self) -> dict[str, Any]:
        """Pickles and deep copies leave out the derived-data cache of
        :meth:`equivalent_action_states` (a copied tensor's in-place version counter restarts,
        so its key could not tell a stale entry); the copy recomputes it."""
        state = dict(self.__dict__)
        state.pop("_equivalent_cache", None)
        return state

    def to(self, device: str | torch.device) -> StructuredMDP:
        """Returns a shallow copy with every tensor on ``device``."""
        new = self.__class__.__new__(self.__class__)
        new.__dict__.update(
            {
                k: v.to(device) if isinstance(v, torch.Tensor) else v
                for k, v in self.__dict__.items()
            }
        )
        return new

    def with_initial(self, initial: ArrayLike, *, name: str = "initial") -> StructuredMDP:
        """A shallow copy whose ``mu0`` is ``initial`` (any positive mass, e.g. 1 per state).

        The mass of ``mu0`` matters to SAL: the return part of the score, ``sum_s mu0(s)
        V^pi(s)`` (Eq. 4), scales with it while the structure term does not.

        Args:
            initial: (S,) non-negative, finite, with a positive sum.
            name: the field named in errors.

        Raises:
            ValueError: naming ``name``, for a wrong shape, a negative / non-finite entry or a
                zero mass.
        """
        mu0 = _to_numpy(name, initial)
        if mu0.shape != (self.num_states,):
            raise ValueError(f"{name}: expected shape ({self.num_states},), got {mu0.shape}")
        if not np.all(np.isfinite(mu0)) or np.any(mu0 < 0):
            s = int(np.flatnonzero(~np.isfinite(mu0) | (mu0 < 0))[0])
            raise ValueError(f"{name}: expected finite masses >= 0, got {mu0[s]} at state {s}")
        if mu0.sum() <= 0:
            raise ValueError(f"{name}: expected a positive total mass, got {mu0.sum()}")
        new = self.to(self.device)
        new.initial = torch.as_tensor(mu0, dtype=torch.float64, device=self.device)
        return new

    def with_features(self, features: ArrayLike, *, name: str = "features") -> StructuredMDP:
        """A shallow copy whose per-pair reward features are ``features`` (P, K) (e.g. a noised
        copy of the task: same dynamics, graph and ``mu0``).

        Raises:
            ValueError: naming ``name``, for a shape other than (P, K) or non-finite entries.
        """
        phi = _to_numpy(name, features)
        if phi.shape != (self.num_pairs, self.num_features):
            raise ValueError(
                f"{name}: expected shape ({self.num_pairs}, {self.num_features}) (pairs, K), "
                f"got {phi.shape}"
            )
        new = self.to(self.device)
        new.features = torch.as_tensor(phi, dtype=torch.float64, device=self.device)
        return new

    def equivalent_action_states(self) -> np.ndarray:
        """(S,) bool: states with several valid actions that are all equivalent.

        Two actions at a state are equivalent when their pairs have the same features and the
        same next-state distribution (e.g. a FrozenLake hole or goal, where every action ends
        the episode). The choice among them changes no return, so the expert's action there
        carries no evidence about the reward and only a spurious one about the structure term
        (see :func:`salnet.model.start.learning_start`).
        """
        # cached per MDP, keyed on the identity and in-place version of every tensor it reads
        # (a copy with a replaced tensor, or an in-place edit, recomputes); a copy is returned
        deps = (self.features, self.state_ptr, self.trans_prob, self.trans_pair, self.trans_next)
        key = tuple(t._version for t in deps)  # noqa: SLF001 (torch's in-place counter)
        cached = self.__dict__.get("_equivalent_cache")
        if (
            cached is not None
            and cached[1] == key
            and all(a is b for a, b in zip(cached[0], deps, strict=True))
        ):
            return cast(np.ndarray, cached[2].copy())
        out = self._equivalent_action_states()
        self.__dict__["_equivalent_cache"] = (deps, key, out.copy())
        return out

    def _equivalent_action_states(self) -> np.ndarray:
        S, P = self.num_states, self.num_pairs
        counts = self.num_valid_actions.cpu().numpy()
        ptr = self.state_ptr.cpu().numpy()
        first = np.repeat(ptr[:-1], counts)  # the first pair of each pair's state
        feats = self.features.cpu().numpy()
        same = np.all(feats == feats[first], axis=1)
        if P and not np.logical_and.reduceat(same, ptr[:-1])[counts > 1].any():
            return np.zeros(S, dtype=bool)  # every choice state has distinct features: done
        trans = sp.csr_matrix(
            (
                self.trans_prob.cpu().numpy(),
                (self.trans_pair.cpu().numpy(), self.trans_next.cpu().numpy()),
            ),
            shape=(P, S),
        )
        diff = abs(trans - trans[first]).max(axis=1).toarray().reshape(-1)
        same &= diff <= 1e-12
        all_same = np.logical_and.reduceat(same, ptr[:-1]) if P else np.zeros(S, bool)
        return all_same & (counts > 1)

    def without_equivalent_actions(self) -> tuple[StructuredMDP, np.ndarray]:
        """This MDP with every :meth:`equivalent_action_states` state reduced to its first
        valid action, and the structure edges at those states removed.

        Such a state's action changes no return, so its only effect on SAL would be through
        the edge term: a neighbour rewarded for agreeing with an arbitrary label, and an edge
        weight fitted to the expert's arbitrary choice there.

        Returns:
            ``(mdp, kept)``: the new MDP (``self`` itself when there is nothing to reduce) and
            the (P',) indices of the kept pairs into this MDP's pairs (for per-pair vectors,
            e.g. ``reward[kept]``).
        """
        eq = self.equivalent_action_states()
        if not eq.any():
            return self, np.arange(self.num_pairs)
        ps = self.pair_state.cpu().numpy()
        first = self.state_ptr.cpu().numpy()[:-1][ps] == np.arange(self.num_pairs)
        kept = np.flatnonzero(~eq[ps] | first)
        new_index = -np.ones(self.num_pairs, dtype=np.int64)
        new_index[kept] = np.arange(len(kept))
        tp = self.trans_pair.cpu().numpy()
        keep_t = new_index[tp] >= 0
        trans = sp.csr_matrix(
            (
                self.trans_prob.cpu().numpy()[keep_t],
                (new_index[tp[keep_t]], self.trans_next.cpu().numpy()[keep_t]),
            ),
            shape=(len(kept), self.num_states),
        )
        e = self.edges.cpu().numpy()
        keep_e = ~(eq[e[:, 0]] | eq[e[:, 1]]) if len(e) else np.zeros(0, bool)
        mu0 = self.initial.cpu().numpy()
        new = StructuredMDP.from_pairs(
            ps[kept],
            self.pair_action.cpu().numpy()[kept],
            trans,
            self.features.cpu().numpy()[kept],
            e[keep_e],
            mu0,
            self.discount,
            self.edge_features.cpu().numpy()[keep_e],
            num_states=self.num_states,
            num_actions=self.num_actions,
            horizon=self.horizon,
            initial_scale=float(mu0.sum()),
        )
        logger.info(
            "%d states with only equivalent actions reduced to one action (%d edges removed)",
            int(eq.sum()),
            int((~keep_e).sum()),
        )
        return new.to(self.device), kept

    # ------------------------------------------------------------------ indexing helpers
    def action_mask(self) -> torch.Tensor:
        """Dense (S, A) boolean valid-action mask (only for MDPs where S*A is small)."""
        mask = torch.zeros(self.num_states, self.num_actions, dtype=torch.bool, device=self.device)
        mask[self.pair_state, self.pair_action] = True
        return mask

    def pair_index(
        self, states: ArrayLike, actions: ArrayLike, *, name: str = "policy"
    ) -> torch.Tensor:
        """Pair indices of ``(states[i], actions[i])``.

        Raises:
            ValueError: if a state is out of range or an action is not valid in its state.
        """
        s, a = _as_long_tensor(states), _as_long_tensor(actions)
        if (
            s.dtype.is_floating_point
            or a.dtype.is_floating_point
            or s.dtype.is_complex
            or a.dtype.is_complex
        ):
            raise ValueError(
                f"{name}: expected integer states and actions, got {s.dtype}, {a.dtype}"
            )
        s, a = s.to(self.device, torch.long), a.to(self.device, torch.long)
        if s.shape != a.shape:
            raise ValueError(f"{name}: states {tuple(s.shape)} and actions {tuple(a.shape)} differ")
        if s.numel() and (s.min() < 0 or s.max() >= self.num_states):
            raise ValueError(f"{name}: state index out of range [0, {self.num_states})")
        bad_a = (a < 0) | (a >= self.num_actions)
        if bool(bad_a.any()):
            i = int(bad_a.nonzero()[0, 0])
            raise ValueError(
                f"{name}: action {int(a[i])} at state {int(s[i])} is outside [0, "
                f"{self.num_actions})"
            )
        key = s * self.num_actions + a
        idx = torch.searchsorted(self.pair_keys, key).clamp(max=self.num_pairs - 1)
        bad = self.pair_keys[idx] != key
        if bool(bad.any()):
            i = int(bad.nonzero()[0, 0])
            raise ValueError(
                f"{name}: action {int(a[i])} is not a valid action of state {int(s[i])}"
            )
        return idx

    # ------------------------------------------------------------------ dense <-> per-pair
    def pair_vector(self, value: ArrayLike, *, name: str = "reward") -> torch.Tensor:
        """A per-pair float64 vector (P,) from any of the layouts users hold.

        Accepts ``(P,)`` (one value per state-action pair, returned as is), ``(S, A)`` (dense,
        e.g. a Gymnasium/seals reward table ``R[s, a]``; entries of invalid actions are ignored)
        or ``(S,)`` (a state reward ``R[s]``, repeated over the state's actions). When
        ``P == S`` (every state has one action) the two 1-D layouts coincide.

        Raises:
            ValueError: for any other shape or a non-finite entry, naming ``name``.
        """
        arr = _to_numpy(name, value, finite=False)  # invalid actions' entries may be anything
        S, A, P = self.num_states, self.num_actions, self.num_pairs
        ps, pa = self.pair_state.cpu().numpy(), self.pair_action.cpu().numpy()
        if arr.shape == (P,):
            out = arr
        elif arr.shape == (S, A):
            out = arr[ps, pa]
        elif arr.shape == (S,):
            out = arr[ps]
        else:
            raise ValueError(
                f"{name}: expected one value per state-action pair ({P},), a dense table "
                f"({S}, {A}) or a state vector ({S},), got {arr.shape}"
            )
        bad = np.flatnonzero(~np.isfinite(out))
        if len(bad):
            p = int(bad[0])
            raise ValueError(
                f"{name}: the value of pair {p} (state {ps[p]}, action {pa[p]}) is {out[p]}; "
                f"all entries of valid actions must be finite"
            )
        return torch.as_tensor(out, dtype=torch.float64, device=self.device)

    def to_dense(
        self, values: ArrayLike, *, fill: float = 0.0, name: str = "values"
    ) -> torch.Tensor:
        """Dense ``(S, A, ...)`` table of per-pair ``values`` (P, ...); invalid actions get
        ``fill``.

        The inverse of :meth:`pair_vector` on valid actions; only for MDPs where S*A is small.
        """
        v = values if isinstance(values, torch.Tensor) else torch.as_tensor(_to_numpy(name, values))
        if v.dim() < 1 or v.shape[0] != self.num_pairs:
            raise ValueError(
                f"{name}: expected shape ({self.num_pairs}, ...) (one row per pair), "
                f"got {tuple(v.shape)}"
            )
        v = v.to(self.device)
        out = torch.full(
            (self.num_states, self.num_actions) + tuple(v.shape[1:]),
            fill,
            dtype=v.dtype,
            device=self.device,
        )
        out[self.pair_state, self.pair_action] = v
        return out

    def dense_transitions(self) -> torch.Tensor:
        """Dense ``T[s, a, s']`` (S, A, S); rows of invalid actions are zero. Small MDPs only."""
        T = torch.zeros(self.num_pairs, self.num_states, dtype=torch.float64, device=self.device)
        T.index_put_((self.trans_pair, self.trans_next), self.trans_prob, accumulate=True)
        return self.to_dense(T, name="transitions")

    def policy_pairs(self, policy: ArrayLike) -> torch.Tensor:
        """(S,) pair index of each state's action under a deterministic policy of shape (S,)."""
        pol = _as_long_tensor(policy)
        if pol.shape != (self.num_states,):
            raise ValueError(
                f"policy: expected shape ({self.num_states},) (one action per state), "
                f"got {tuple(pol.shape)}"
            )
        return self.pair_index(torch.arange(self.num_states), pol, name="policy")

    def expected_next(self, values: torch.Tensor) -> torch.Tensor:
        """``sum_s' T(p, s') values[s', ...]`` for every pair p.

        Args:
            values: (S,) or (S, B).

        Returns:
            (P,) or (P, B). Differentiable in ``values``.
        """
        w = self.trans_prob.to(values.dtype)
        contrib = values[self.trans_next] * (w if values.dim() == 1 else w[:, None])
        out = values.new_zeros((self.num_pairs,) + tuple(values.shape[1:]))
        return out.index_add(0, self.trans_pair, contrib)

    def policy_matrix(self, pairs: torch.Tensor) -> torch.Tensor:
        """Dense ``P_pi[s, s']`` for the policy whose state ``s`` plays pair ``pairs[s]``."""
        S = self.num_states
        row_of_pair = torch.full((self.num_pairs,), -1, dtype=torch.long, device=self.device)
        row_of_pair[pairs] = torch.arange(S, device=self.device)
        rows = row_of_pair[self.trans_pair]
        keep = rows >= 0
        M = torch.zeros(S, S, dtype=torch.float64, device=self.device)
        M.index_put_((rows[keep], self.trans_next[keep]), self.trans_prob[keep], accumulate=True)
        return M

    def policy_sparse(self, pairs: torch.Tensor) -> sp.csr_matrix:
        """Sparse scipy ``P_pi`` (S x S) for the policy playing ``pairs[s]`` at state s."""
        S = self.num_states
        row_of_pair = np.full(self.num_pairs, -1, dtype=np.int64)
        row_of_pair[pairs.cpu().numpy()] = np.arange(S)
        rows = row_of_pair[self.trans_pair.cpu().numpy()]
        keep = rows >= 0
        return sp.csr_matrix(
            (
                self.trans_prob.cpu().numpy()[keep],
                (rows[keep], self.trans_next.cpu().numpy()[keep]),
            ),
            shape=(S, S),
        )

    def transition_graph(self) -> sp.csr_matrix:
        """Boolean S x S adjacency: ``s -> s'`` if ``T(s, a, s') > 0`` for some valid ``a``."""
        S = self.num_states
        rows = self.pair_state[self.trans_pair].cpu().numpy()
        cols = self.trans_next.cpu().numpy()
        return sp.csr_matrix((np.ones(len(rows), bool), (rows, cols)), shape=(S, S))

    def edges_at(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Incidence of the structure graph, each edge listed from both ends.

        Returns:
            ``(node, other, edge)``, three (2E,) tensors: edge ``edge[i]`` joins ``node[i]`` and
            ``other[i]``.
        """
        e = self.edges
        node = torch.cat([e[:, 0], e[:, 1]])
        other = torch.cat([e[:, 1], e[:, 0]])
        idx = torch.arange(self.num_edges, device=self.device)
        return node, other, torch.cat([idx, idx])

    # ------------------------------------------------------------------ layered structure
    def layers(self) -> np.ndarray:
        """Time step at which each state can be occupied, for a layered finite-horizon MDP.

        A finite-horizon MDP is *layered* when every state with two or more valid actions can be
        occupied at one time step ``t < H`` only (e.g. reach -> preshape -> grasp). Then a
        one-state deviation leaves the occupancy of that state unchanged and changes the return
        by exactly occupancy x advantage.

        Returns:
            (S,) int array: the time step of each state (``-1`` if never reachable before ``H``
            from ``initial``; single-action states that recur get their first time).

        Raises:
            ValueError: if the MDP has no horizon, or a multi-action state is reachable at two
                different time steps.
        """
        if self.horizon is None:
            raise ValueError("layers: only defined for finite-horizon MDPs (horizon=None here)")
        if self._layers is not None:
            return self._layers.time
        G = self.transition_graph().T.tocsr()
        reach = self.initial.cpu().numpy() > 0
        time = np.full(self.num_states, -1, dtype=np.int64)
        multi = self.num_valid_actions.cpu().numpy() > 1
        for t in range(self.horizon):
            clash = reach & (time >= 0) & multi
            if clash.any():
                s = int(np.argmax(clash))
                raise ValueError(
                    f"horizon: state {s} has {int(self.num_valid_actions[s])} actions and is "
                    f"reachable at time steps {time[s]} and {t}; the finite-horizon one-state "
                    f"likelihood needs a layered MDP (add the time step to the state)"
                )
            time[reach & (time < 0)] = t
            if not reach.any():
                break
            reach = (G @ reach.astype(np.int8)) > 0
        self._layers = _Layers(time)
        return time


def weakly_connected_components(mdp: StructuredMDP) -> tuple[int, np.ndarray]:
    """Algorithm 1 of the paper: components of the structure graph joined by transitions.

    Starting from the connected components of ``(S, E)``, any two components joined by a non-zero
    transition ``T(s, a, s') != 0`` are merged until nothing changes. The fixed point is exactly the
    set of weakly connected components of the union of ``E`` and the transition graph, which is
    what this computes (scipy's ``connected_components``).

    Returns:
        ``(n_components, labels)`` with ``labels`` (S,) the component of each state.
    """
    S = mdp.num_states
    e = mdp.edges.cpu().numpy()
    structure = sp.csr_matrix((np.ones(len(e), bool), (e[:, 0], e[:, 1])), shape=(S, S))
    union = (structure + mdp.transition_graph()).astype(bool)
    return connected_components(union, directed=True, connection="weak")


def _checked_pairs(
    pair_state: np.ndarray, pair_action: np.ndarray, S: int, A: int
) -> tuple[np.ndarray, np.ndarray]:
    """``(keys, counts)``: the sorted pair keys ``s * A + a`` and the valid actions per state;
    refuses an empty MDP, duplicate pairs and states without an action."""
    P = len(pair_state)
    if S < 1 or A < 1:
        raise ValueError(f"MDP needs at least one state and one action, got S={S}, A={A}")
    keys = pair_state * A + pair_action
    if P > 1 and np.any(np.diff(keys) <= 0):
        i = int(np.argmin(np.diff(keys)))
        raise ValueError(
            f"pairs: duplicate state-action pair (state {pair_state[i]}, action {pair_action[i]})"
        )
    counts = np.bincount(pair_state, minlength=S)
    if np.any(counts == 0):
        s = int(np.argmin(counts))
        raise ValueError(f"action_mask: state {s} has no valid action; every state needs one")
    return keys, counts


def _checked_transitions(
    pair_state: np.ndarray,
    pair_action: np.ndarray,
    trans_pair: np.ndarray,
    trans_next: np.ndarray,
    trans_prob: np.ndarray,
    S: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The non-zero sparse transitions, after checking indices, signs and row sums."""
    P = len(pair_state)
    if len(trans_next) and (trans_next.min() < 0 or trans_next.max() >= S):
        bad = int(np.argmax((trans_next < 0) | (trans_next >= S)))
        raise ValueError(
            f"transitions: next-state index {trans_next[bad]} out of range [0, {S}) "
            f"for (state {pair_state[trans_pair[bad]]}, action {pair_action[trans_pair[bad]]})"
        )
    if np.any(trans_prob < 0):
        bad = int(np.argmax(trans_prob < 0))
        raise ValueError(
            f"transitions: negative probability {trans_prob[bad]} for (state "
            f"{pair_state[trans_pair[bad]]}, action {pair_action[trans_pair[bad]]})"
        )
    nz = trans_prob != 0
    trans_pair, trans_next, trans_prob = trans_pair[nz], trans_next[nz], trans_prob[nz]
    row_sum = np.bincount(trans_pair, weights=trans_prob, minlength=P)
    if np.any(np.abs(row_sum - 1) > _PROB_ATOL):
        p = int(np.argmax(np.abs(row_sum - 1)))
        raise ValueError(
            f"transitions: T[{pair_state[p]}, {pair_action[p]}, :] sums to {row_sum[p]:.6g}, "
            f"expected 1"
        )
    return trans_pair, trans_next, trans_prob


def _checked_edges(edges: ArrayLike, S: int) -> np.ndarray:
    """(E, 2) the undirected edges with ``u < v``; refuses out-of-range states, self-loops and
    duplicates."""
    e = _to_index("edges", edges)
    if e.size == 0:
        e = np.zeros((0, 2), dtype=np.int64)
    if e.ndim != 2 or e.shape[1] != 2:
        raise ValueError(f"edges: expected shape (E, 2), got {e.shape}")
    if len(e) and (e.min() < 0 or e.max() >= S):
        bad = int(np.argmax((e < 0).any(1) | (e >= S).any(1)))
        raise ValueError(
            f"edges: edge {bad} = {tuple(e[bad].tolist())} has a state outside [0, {S})"
        )
    loops = np.nonzero(e[:, 0] == e[:, 1])[0]
    if len(loops):
        raise ValueError(f"edges: edge {loops[0]} = {tuple(e[loops[0]].tolist())} is a self-loop")
    canon = np.sort(e, axis=1)
    _, first, cnt = np.unique(canon, axis=0, return_index=True, return_counts=True)
    if np.any(cnt > 1):
        dup = canon[first[np.argmax(cnt > 1)]]
        raise ValueError(
            f"edges: duplicate edge {tuple(int(x) for x in dup)}; list each undirected edge once"
        )
    return canon


def _checked_edge_features(edge_features: ArrayLike | None, E: int) -> np.ndarray:
    """(E, L) edge features ``psi`` (a constant 1 when ``None``)."""
    if edge_features is None:
        return np.ones((E, 1))
    psi = _to_numpy("edge_features", edge_features)
    if psi.ndim == 1:
        psi = psi[:, None]
    if psi.ndim != 2 or psi.shape[0] != E:
        raise ValueError(f"edge_features: expected shape (E, L) with E = {E}, got {psi.shape}")
    return psi


def _checked_initial(initial: ArrayLike, S: int, initial_scale: float) -> np.ndarray:
    """(S,) the start distribution ``mu0``, non-negative and summing to ``initial_scale``."""
    mu0 = _to_numpy("initial", initial)
    if mu0.shape != (S,):
        raise ValueError(f"initial: expected shape ({S},), got {mu0.shape}")
    if np.any(mu0 < 0):
        s = int(np.argmin(mu0))
        raise ValueError(f"initial: negative mass {mu0[s]} at state {s}")
    if (
        not isinstance(initial_scale, (int, float, np.number))
        or not np.isfinite(initial_scale)
        or initial_scale <= 0
    ):
        raise ValueError(f"initial_scale: expected a positive number, got {initial_scale}")
    if abs(mu0.sum() - initial_scale) > 1e-6 * max(1.0, initial_scale):
        raise ValueError(
            f"initial: sums to {mu0.sum():.6g}, expected {initial_scale:g} "
            f"(a distribution{' scaled by initial_scale' if initial_scale != 1 else ''})"
        )
    return mu0


def _checked_objective(discount: float, horizon: int | None) -> tuple[float, int | None]:
    """``(gamma, horizon)``: gamma in [0, 1) without a horizon, in [0, 1] with one."""
    gamma = _real("discount", discount)
    if horizon is None:
        if not 0.0 <= gamma < 1.0:
            raise ValueError(
                f"discount: expected gamma in [0, 1) for the infinite-horizon objective, got "
                f"{gamma}; pass horizon=H for an undiscounted finite-horizon objective"
            )
        return gamma, None
    horizon = _count("horizon", horizon)
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"discount: expected gamma in [0, 1] with a horizon, got {gamma}")
    return gamma, horizon
