"""MAP inference in Potts Markov random fields on general graphs.

Algorithm 2 of Boularias, Kroemer & Peters (2012), "Structured Apprenticeship
Learning", reduces planning to one MRF inference problem per time step: nodes are
states, labels are actions, node potentials are ``Q_alpha^t(s, a)`` and edge
potentials ``R_beta`` reward neighbouring states that pick the same action
(the associative Markov network of section 2.3). This module solves that problem,

    maximise  F(y) = sum_s scores[s, y_s] + sum_{e=(i, j)} w_e * [y_i == y_j],   (1)

with ``scores`` of shape (S, L) (``-inf`` marks a label that is not allowed at a
node) and one non-negative weight per undirected edge. Everything here speaks in
terms of scores to *maximise*; the min-cut code converts to costs internally.

Functions:
    potts_energy: evaluate (1); pure, so tests can check optimisers against it.
    alpha_expansion: alpha-expansion (Boykov, Veksler & Zabih 2001, "Fast
        approximate energy minimization via graph cuts", PAMI 23(11)), the method
        the paper adopts (section 3.6).
    expansion_move: one optimal alpha-expansion move (BVZ section 4).
    icm: iterated conditional modes (Besag 1986), a baseline.
    exact_map: enumeration of all labellings, ground truth for tests.
    solve_binary_pymaxflow / solve_binary_scipy: the min-cut backends.

Index conventions: node ``s`` of an H x W grid is ``s = r * W + c`` (row-major);
``edges[e] = (i, j)`` lists each undirected edge once, ``i != j``; labels are
``int64`` in ``[0, L)``.

Binary sub-problem (the interface every backend implements): for ``x`` in
{0, 1}^n minimise

    B(x) = sum_i cost0[i] * (1 - x_i) + cost1[i] * x_i
           + sum_k pair_w[k] * [x_{pair_i[k]} != x_{pair_j[k]}],   pair_w >= 0.  (2)

For the Potts model every expansion move reduces to (2) with only symmetric
pairwise terms (see :func:`_expansion_binary_problem`), so one undirected
capacity per pair suffices.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order, maximum_flow

from salnet.checks import check_positive_int

logger = logging.getLogger(__name__)

__all__ = [
    "BACKENDS",
    "DEFAULT_TIE_RTOL",
    "SCIPY_CAPACITY_BITS",
    "PottsGraph",
    "alpha_expansion",
    "check_alpha_expansion_options",
    "exact_map",
    "expansion_move",
    "icm",
    "potts_energy",
    "scipy_cut_error_bound",
    "solve_binary_pymaxflow",
    "solve_binary_scipy",
]

SCIPY_CAPACITY_BITS = 30
"""The scipy backend maps capacities to integers no larger than ``2**30``."""

DEFAULT_TIE_RTOL = 1e-11
"""Default relative tie tolerance of :func:`alpha_expansion` and :func:`expansion_move`: a
node's scores within ``DEFAULT_TIE_RTOL * (|a| + |b|)`` of each other are merged into an exact
tie before the moves (:func:`_merge_ties`)."""

BinarySolver = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]


# --------------------------------------------------------------------------- #
# Validation helpers                                                          #
# --------------------------------------------------------------------------- #
def _to_numpy(x: Any) -> np.ndarray:
    """Converts a numpy array, torch tensor or nested sequence to numpy."""
    if hasattr(x, "detach") and hasattr(x, "cpu"):  # torch.Tensor, without importing torch
        x = x.detach().cpu().numpy()
    return np.asarray(x)


def _check_scores(scores: Any, *, need_finite_row: bool) -> np.ndarray:
    arr = _to_numpy(scores)
    if arr.ndim != 2 or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise ValueError(
            f"scores must have shape (S, L) with S >= 1 and L >= 1, got shape {arr.shape}"
        )
    if arr.dtype == np.bool_ or not (
        np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)
    ):
        raise ValueError(f"scores must be a real float array, got dtype {arr.dtype}")
    arr = arr.astype(np.float64, copy=False)
    finite = np.isfinite(arr)
    if finite.all():
        return arr
    if np.isnan(arr).any():
        s, a = np.argwhere(np.isnan(arr))[0]
        raise ValueError(f"scores must not contain NaN, got NaN at scores[{s}, {a}]")
    if np.isposinf(arr).any():
        s, a = np.argwhere(np.isposinf(arr))[0]
        raise ValueError(
            f"scores must be finite or -inf (label not allowed), got +inf at scores[{s}, {a}]"
        )
    if need_finite_row:
        empty = np.flatnonzero(~finite.any(axis=1))
        if len(empty):
            raise ValueError(
                f"scores must allow at least one label per node, but row {empty[0]} "
                f"(node {empty[0]}) is all -inf"
            )
    return arr


def _check_edges(edges: Any, edge_weights: Any, n_nodes: int, *, allow_negative: bool):
    e = _to_numpy(edges)
    if e.size == 0:
        e = e.reshape(0, 2)
    if e.ndim != 2 or e.shape[1] != 2:
        raise ValueError(f"edges must have shape (E, 2), got shape {e.shape}")
    if len(e) and (e.dtype == np.bool_ or not np.issubdtype(e.dtype, np.integer)):
        raise ValueError(f"edges must be an integer array, got dtype {e.dtype}")
    e = e.astype(np.int64, copy=False)
    bad = np.flatnonzero(((e < 0) | (e >= n_nodes)).any(axis=1))
    if len(bad):
        raise ValueError(
            f"edges must index nodes in [0, {n_nodes}), got edges[{bad[0]}] = {e[bad[0]].tolist()}"
        )
    loops = np.flatnonzero(e[:, 0] == e[:, 1])
    if len(loops):
        raise ValueError(
            f"edges must not contain self-loops, got edges[{loops[0]}] = {e[loops[0]].tolist()}"
        )
    if len(e):
        key = np.minimum(e[:, 0], e[:, 1]) * n_nodes + np.maximum(e[:, 0], e[:, 1])
        _, first = np.unique(key, return_index=True)
        if len(first) < len(key):
            is_first = np.zeros(len(key), dtype=bool)
            is_first[first] = True
            k = np.flatnonzero(~is_first)[0]
            raise ValueError(
                f"edges must list each undirected edge once, got edges[{k}] = "
                f"{e[k].tolist()} repeating an earlier edge"
            )

    w = _to_numpy(edge_weights)
    if w.ndim == 0:
        raise ValueError(f"edge_weights must have shape (E,) = ({len(e)},), got a scalar")
    if w.shape != (len(e),):
        raise ValueError(f"edge_weights must have shape (E,) = ({len(e)},), got shape {w.shape}")
    if len(w) and (
        w.dtype == np.bool_
        or not (np.issubdtype(w.dtype, np.floating) or np.issubdtype(w.dtype, np.integer))
    ):
        raise ValueError(f"edge_weights must be a real float array, got dtype {w.dtype}")
    w = w.astype(np.float64, copy=False)
    nonfinite = np.flatnonzero(~np.isfinite(w))
    if len(nonfinite):
        k = nonfinite[0]
        raise ValueError(f"edge_weights must be finite, got edge_weights[{k}] = {w[k]}")
    if not allow_negative:
        neg = np.flatnonzero(w < 0)
        if len(neg):
            k = neg[0]
            raise ValueError(
                f"edge_weights must be non-negative (a negative Potts weight makes the "
                f"energy non-submodular), got edge_weights[{k}] = {w[k]} on edge "
                f"{e[k].tolist()}"
            )
    return e, w


def _check_labels(labels: Any, scores: np.ndarray, name: str, *, require_valid: bool):
    y = _to_numpy(labels)
    n_nodes, n_labels = scores.shape
    if y.shape != (n_nodes,):
        raise ValueError(f"{name} must have shape (S,) = ({n_nodes},), got shape {y.shape}")
    if y.dtype == np.bool_ or not np.issubdtype(y.dtype, np.integer):
        raise ValueError(f"{name} must be an integer array, got dtype {y.dtype}")
    y = y.astype(np.int64)  # always a copy: callers mutate it
    if y.min(initial=0) < 0 or y.max(initial=0) >= n_labels:
        s = np.flatnonzero((y < 0) | (y >= n_labels))[0]
        raise ValueError(f"{name} must be labels in [0, {n_labels}), got {name}[{s}] = {y[s]}")
    if require_valid:
        invalid = np.flatnonzero(np.isneginf(scores[np.arange(n_nodes), y]))
        if len(invalid):
            s = invalid[0]
            raise ValueError(
                f"{name} must use allowed labels only, got {name}[{s}] = {y[s]} but "
                f"scores[{s}, {y[s]}] = -inf"
            )
    return y


def _check_backend(backend: Any) -> BinarySolver:
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {sorted(BACKENDS)}, got {backend!r}")
    return BACKENDS[backend]


# --------------------------------------------------------------------------- #
# Objective                                                                   #
# --------------------------------------------------------------------------- #
def _energy(scores: np.ndarray, edges: np.ndarray, w: np.ndarray, y: np.ndarray) -> float:
    unary = scores[np.arange(len(y)), y].sum()
    pair = w[y[edges[:, 0]] == y[edges[:, 1]]].sum()
    return float(unary + pair)


def potts_energy(scores: Any, edges: Any, edge_weights: Any, labels: Any) -> float:
    """Evaluates the Potts objective (1), a score to maximise.

    ``F(y) = sum_s scores[s, y_s] + sum_e edge_weights[e] * [y_i == y_j]``.

    Args:
        scores: (S, L) float array or tensor; ``-inf`` marks a forbidden label.
        edges: (E, 2) integer array, each undirected edge once, no self-loops.
        edge_weights: (E,) finite weights (any sign is accepted here).
        labels: (S,) integer labels in ``[0, L)``.

    Returns:
        The objective value; ``-inf`` if some node takes a forbidden label.

    Raises:
        ValueError: on a malformed shape, dtype or value of any argument.
    """
    s = _check_scores(scores, need_finite_row=False)
    e, w = _check_edges(edges, edge_weights, s.shape[0], allow_negative=True)
    y = _check_labels(labels, s, "labels", require_valid=False)
    return _energy(s, e, w, y)


# --------------------------------------------------------------------------- #
# Min-cut backends for the binary problem (2)                                 #
# --------------------------------------------------------------------------- #
def _terminal_caps(cost0: np.ndarray, cost1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Source/sink capacities of (2) up to a constant.

    A node on the sink side has ``x = 1`` and cuts its source edge, so the source
    capacity carries the extra cost of ``x = 1``; the sink capacity that of ``x = 0``.
    """
    diff = cost1 - cost0
    return np.maximum(diff, 0.0), np.maximum(-diff, 0.0)


def solve_binary_pymaxflow(
    cost0: np.ndarray,
    cost1: np.ndarray,
    pair_i: np.ndarray,
    pair_j: np.ndarray,
    pair_w: np.ndarray,
) -> np.ndarray:
    """Minimises the binary energy (2) exactly with PyMaxflow (Boykov-Kolmogorov).

    Capacities are doubles, so the cut is optimal up to float round-off. Note:
    PyMaxflow wraps Kolmogorov's maxflow code and is licensed under the GPL
    (version 3 or later); a project that distributes this backend must respect
    that licence. The ``"scipy"`` backend is a BSD-licensed alternative.

    Args:
        cost0: (n,) finite cost of ``x_i = 0``.
        cost1: (n,) finite cost of ``x_i = 1``.
        pair_i: (m,) int64 node indices in ``[0, n)``.
        pair_j: (m,) int64 node indices in ``[0, n)``, ``pair_i != pair_j``.
        pair_w: (m,) non-negative cost of ``x_{pair_i} != x_{pair_j}``.

    Returns:
        (n,) bool array ``x`` minimising (2).
    """
    import maxflow  # GPL; imported only when this backend is used

    n = len(cost0)
    src, snk = _terminal_caps(cost0, cost1)
    graph = maxflow.Graph[float](n, len(pair_w))
    nodes = graph.add_nodes(n)
    if len(pair_w):
        graph.add_edges(
            np.ascontiguousarray(nodes[pair_i]),
            np.ascontiguousarray(nodes[pair_j]),
            np.ascontiguousarray(pair_w, dtype=np.float64),
            np.ascontiguousarray(pair_w, dtype=np.float64),
        )
    graph.add_grid_tedges(nodes, src, snk)
    graph.maxflow()
    return np.asarray(graph.get_grid_segments(nodes), dtype=bool)


def _scipy_network(
    cost0: np.ndarray,
    cost1: np.ndarray,
    pair_i: np.ndarray,
    pair_j: np.ndarray,
    pair_w: np.ndarray,
) -> tuple[sp.csr_array | None, float, bool]:
    """Builds the clipped float flow network of (2) for the scipy backend.

    Nodes ``0..n-1`` are the variables, ``n`` the source, ``n + 1`` the sink. With
    ``U = min(total source capacity, total sink capacity)`` -- the value of one of
    the two trivial cuts, hence at least the minimum cut -- every capacity is
    clipped to ``2 U``: an edge above ``U`` is in no minimum cut, before or after
    clipping, so the optimum is unchanged.

    Returns:
        ``(caps, C, trivial_x)``: the (n + 2, n + 2) float capacity matrix with
        duplicates summed, the scale ``C = max(U, max_u,v c(u, v) + c(v, u))`` and,
        when ``U == 0`` (``caps`` is None then), the constant optimal ``x``.
    """
    n = len(cost0)
    with np.errstate(over="ignore", invalid="ignore"):
        src, snk = _terminal_caps(cost0, cost1)
        total_src, total_snk = float(src.sum()), float(snk.sum())
        top = float(2.0 * pair_w.max(initial=0.0))
    if not (math.isfinite(total_src) and math.isfinite(total_snk) and math.isfinite(top)):
        raise ValueError(
            f"scipy backend: capacities beyond the float64 range (total source capacity "
            f"{total_src:.3g}, total sink capacity {total_snk:.3g}, largest pair capacity in "
            f"both directions {top:.3g}); rescale the problem below ~1e307"
        )
    bound = min(total_src, total_snk)
    if bound <= 0.0:
        # all-keep cuts only sink edges (value total_snk), all-switch only source edges
        return None, 0.0, total_snk > 0.0
    nodes = np.arange(n, dtype=np.int64)
    rows = np.concatenate([pair_i, pair_j, np.full(n, n), nodes])
    cols = np.concatenate([pair_j, pair_i, nodes, np.full(n, n + 1)])
    vals = np.minimum(np.concatenate([pair_w, pair_w, src, snk]), 2.0 * bound)
    caps = sp.csr_array((vals, (rows, cols)), shape=(n + 2, n + 2))
    caps.sum_duplicates()
    sym = caps + caps.T
    return caps, max(bound, float(sym.max())), False


def scipy_cut_error_bound(
    cost0: np.ndarray,
    cost1: np.ndarray,
    pair_i: np.ndarray,
    pair_j: np.ndarray,
    pair_w: np.ndarray,
) -> float:
    """Upper bound on ``B(x_scipy) - min_x B(x)`` for the scipy backend.

    See :func:`solve_binary_scipy` for the derivation: ``(n + m) * C / 2**30``.

    Args:
        cost0, cost1, pair_i, pair_j, pair_w: as in :func:`solve_binary_scipy`.

    Returns:
        The bound, in the units of (2); 0 when the problem is solved without a flow.
    """
    _, scale, _ = _scipy_network(cost0, cost1, pair_i, pair_j, pair_w)
    return (len(cost0) + len(pair_w)) * scale / 2.0**SCIPY_CAPACITY_BITS


def solve_binary_scipy(
    cost0: np.ndarray,
    cost1: np.ndarray,
    pair_i: np.ndarray,
    pair_j: np.ndarray,
    pair_w: np.ndarray,
) -> np.ndarray:
    """Minimises the binary energy (2) with ``scipy.sparse.csgraph.maximum_flow``.

    scipy's max-flow needs int32 capacities. Let ``U`` be the smaller of the total
    source and total sink capacity (the value of a trivial cut, so ``U >= min B``
    up to a constant); capacities are first clipped to ``2 U``, which changes no
    minimum cut, and then each capacity ``c`` becomes ``round(c / q)`` with quantum
    ``q = C / 2**30``, ``C = max(U, max_{u,v} c(u, v) + c(v, u)) <= 4 U``. This keeps
    every capacity, residual and the flow value below ``2**31``. Each capacity moves
    by at most ``q / 2`` and a cut crosses at most ``n + m`` of them (one terminal
    edge per node, one direction per pair), so the returned ``x`` satisfies

        B(x) - min B <= (n + m) * q = (n + m) * C * 2**-30 <= (n + m) * U * 2**-28,

    i.e. roughly a 1e-9 relative error per variable or pair (see
    :func:`scipy_cut_error_bound`). The cut is read off the residual graph: nodes
    reachable from the source by a breadth-first search keep ``x = 0``.

    Args:
        cost0: (n,) finite cost of ``x_i = 0``.
        cost1: (n,) finite cost of ``x_i = 1``.
        pair_i: (m,) int64 node indices in ``[0, n)``.
        pair_j: (m,) int64 node indices in ``[0, n)``, ``pair_i != pair_j``.
        pair_w: (m,) non-negative cost of ``x_{pair_i} != x_{pair_j}``.

    Returns:
        (n,) bool array ``x`` minimising (2) within the bound above.
    """
    n = len(cost0)
    caps, scale, trivial_x = _scipy_network(cost0, cost1, pair_i, pair_j, pair_w)
    if caps is None:
        return np.full(n, trivial_x, dtype=bool)
    source, sink = n, n + 1
    # c / q computed as (c / C) * 2**30: dividing by q = C / 2**30 directly underflows to a zero
    # quantum (and garbage capacities) when C is subnormal.
    units = np.rint(caps.data / scale * 2.0**SCIPY_CAPACITY_BITS)
    assert np.all(np.isfinite(units)) and units.max(initial=0) < 2.0**31, "capacity overflow"
    ints = sp.csr_array(
        (units.astype(np.int32), caps.indices, caps.indptr),
        shape=caps.shape,
    )
    ints.eliminate_zeros()
    flow = maximum_flow(ints, source, sink).flow
    residual = sp.csr_array(ints - flow)
    residual.eliminate_zeros()
    assert residual.nnz == 0 or residual.data.min() > 0, "negative residual capacity"
    reachable = breadth_first_order(residual, source, directed=True, return_predecessors=False)
    x = np.ones(n + 2, dtype=bool)
    x[reachable] = False
    return x[:n]


BACKENDS: dict[str, BinarySolver] = {
    "pymaxflow": solve_binary_pymaxflow,
    "scipy": solve_binary_scipy,
}
"""Min-cut backends by name; each solves the binary problem (2)."""


# --------------------------------------------------------------------------- #
# Alpha-expansion                                                             #
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class _Graph:
    """Edge arrays of one problem, built once per call and shared by all its moves.

    Each undirected edge (i, j) appears twice in the directed lists ``u -> v``: first as
    ``i -> j`` (the first E entries), then as ``j -> i``, so that the terms an edge adds to
    either end are computed by one vectorised expression and one ``bincount``.
    """

    n_nodes: int
    ei: np.ndarray  # (E,) first end of each edge, contiguous
    ej: np.ndarray  # (E,) second end
    w: np.ndarray  # (E,) weights
    half_w: np.ndarray  # (E,) w / 2
    u: np.ndarray  # (2E,) directed edge sources: ei then ej
    v: np.ndarray  # (2E,) directed edge targets: ej then ei
    half_w2: np.ndarray  # (2E,) half the weights of the directed edges
    deg_w: np.ndarray  # (S,) sum of the weights at each node
    half_deg: np.ndarray  # (S,) deg_w / 2
    flow_order: np.ndarray  # (E,) the order the edges are given to PyMaxflow in (see of())
    ei32: np.ndarray  # (E,) ei[flow_order] as uint32, for PyMaxflow
    ej32: np.ndarray  # (E,) ej[flow_order] as uint32
    nodes: np.ndarray  # (S,) arange
    nodes32: np.ndarray  # (S,) arange as uint32
    zeros: np.ndarray  # (S,) zeros (read-only use)
    gain_eps: float  # round-off allowance of a move's gain bound, in units of its terms

    @classmethod
    def of(cls, n_nodes: int, edges: np.ndarray, w: np.ndarray) -> _Graph:
        ei = np.ascontiguousarray(edges[:, 0], dtype=np.int64)
        ej = np.ascontiguousarray(edges[:, 1], dtype=np.int64)
        w = np.ascontiguousarray(w, dtype=np.float64)
        u, v = np.concatenate([ei, ej]), np.concatenate([ej, ei])
        w2 = np.concatenate([w, w])
        deg = np.bincount(u, w2, minlength=n_nodes)
        # Boykov-Kolmogorov's search visits a node's arcs last-added first, and its speed
        # depends on that order: by decreasing index distance j - i (on grid_edges' grids,
        # the vertical edges before the horizontal ones) measured 1.3-1.5x faster whole
        # expansions than grid_edges' own order on 300x300 Algorithm 2 steps
        order = np.argsort(ei - ej, kind="stable")
        return cls(
            n_nodes,
            ei,
            ej,
            w,
            0.5 * w,
            u,
            v,
            0.5 * w2,
            deg,
            0.5 * deg,
            order,
            ei[order].astype(np.uint32),
            ej[order].astype(np.uint32),
            np.arange(n_nodes),
            np.arange(n_nodes, dtype=np.uint32),
            np.zeros(n_nodes),
            _gain_eps(int(np.bincount(u, minlength=n_nodes).max(initial=0))),
        )


def _gain_eps(max_degree: int) -> float:
    """Round-off allowance of :meth:`_Expansion.trim`'s gain bound, relative to the move's terms.

    The bound sums ``own = d + cut`` over the switching nodes. ``d`` and ``cut`` are sums of at
    most ``2 * max_degree + 3`` terms of at most ``|s[s, y_s]| + |s[s, alpha]| + deg_w(s)`` in
    all (the node's ``raw``), so each ``own`` is within ``(4 max_degree + 8) eps raw`` of its
    exact value and ``|own| <= 2 raw``; numpy's pairwise sum of ``own`` errs by at most ``64 eps``
    of ``sum |own|`` (the bound :meth:`_Expansion.excess` also uses). Doubled for safety."""
    eps = float(np.finfo(np.float64).eps)
    return 2.0 * ((4 * max_degree + 8) + 2 * 64) * eps


class _Expansion:
    """One alpha-expansion run: the binary problem (2) of every move, vectorised over nodes.

    ``x_s = 1`` means node s switches to ``alpha``. Only *active* nodes -- alpha allowed and
    ``labels[s] != alpha`` -- can switch; nodes where alpha is forbidden keep their label, and
    nodes already at alpha are unchanged either way. In cost form (cost = -score) an edge
    (i, j) between two active nodes costs:

        same current label (y_i == y_j):  E00 = E11 = -w, E01 = E10 = 0,
            i.e. -w + w [x_i != x_j]                 -> pair weight w;
        different labels (y_i != y_j):    E00 = E01 = E10 = 0, E11 = -w,
            i.e. -w x_i x_j = -(w/2) x_i - (w/2) x_j + (w/2) [x_i != x_j]
                                             -> pair weight w/2, cost of x = 1 -= w/2 at both.

    Both are submodular for w >= 0 (E00 + E11 <= E01 + E10) and the second is the pairwise
    equivalent of BVZ's auxiliary-node construction. An edge from active i to fixed j (label
    y_j) is unary: it adds ``w ([y_i == y_j] - [alpha == y_j])`` to the cost of ``x_i = 1``.
    Only the difference ``d = cost1 - cost0`` matters, so constants are dropped.

    Summed over the neighbours v of an active node u, with ``N[l, u]`` the weight of u's
    neighbours labelled l and ``O[u]`` the weight of those not labelled ``y_u``, these terms are

        d[u] = (s[u, y_u] - s[u, alpha]) - (O[u] + N[alpha, u]) / 2
               + (F[alpha, u] + G[alpha, u]) / 2,

    where the last term corrects the neighbours held fixed because alpha is forbidden there
    (``F``: their weight, ``G``: their weight with u's label; both zero where alpha is allowed
    everywhere). The score difference and the edge part are computed apart and added once, so
    that a node whose two scores are equal (see :func:`_merge_ties`) gets exactly the edge
    part, with no round-off from the scores' magnitude. ``N``, ``O`` and everything without
    alpha depend on the labelling alone and are refreshed only when a move is accepted, so a
    move costs a few length-S operations and its max-flow. The problem is posed on all S nodes
    with all E edges (pair weight 0 and ``d = 0`` where a node is not active), so the edge
    index arrays are fixed for the run.

    ``scores`` are the tie-merged scores (:func:`_merge_ties`); every gain is of (1) on them.
    """

    def __init__(
        self,
        scores: np.ndarray,
        g: _Graph,
        labels: np.ndarray,
        solver: BinarySolver,
        tie_rtol: float = 0.0,
    ) -> None:
        self.g = g
        self.tie_rtol = tie_rtol
        n_labels = scores.shape[1]
        self.n_labels = n_labels
        self.s_t = np.ascontiguousarray(scores.T)  # (L, S)
        self.allowed_t = self.s_t > -np.inf
        # per label with forbidden nodes: the directed edges into them, and the weight at
        # each node of its neighbours where the label is forbidden (halved)
        self.forbidden_v: dict[int, np.ndarray] = {}
        self.half_f: dict[int, np.ndarray] = {}
        if np.count_nonzero(self.allowed_t) < self.allowed_t.size:
            forbidden = ~self.allowed_t
            for a in np.flatnonzero(forbidden.any(axis=1)).tolist():
                f_v = forbidden[a][g.v]
                self.forbidden_v[a] = f_v
                self.half_f[a] = np.bincount(g.u, g.half_w2 * f_v, minlength=g.n_nodes)
        self.solver = solver
        self.nodes, self.zeros = g.nodes, g.zeros
        self.abs_t = np.abs(self.s_t)  # (L, S) |scores|, the magnitudes of the tie charge
        self._local = np.empty(g.n_nodes, dtype=np.uint32)  # buffer of _trim
        self.set_labels(labels)

    def set_labels(
        self, labels: np.ndarray, switched: tuple[np.ndarray, int] | None = None
    ) -> None:
        """Caches everything that depends on the labelling but not on alpha.

        ``switched = (x, alpha)``: ``labels`` is the previous labelling with the nodes ``x``
        set to ``alpha`` (an accepted move), so the cached current scores are updated only
        there; every other cache is recomputed in full, in the same operation order (the
        values are bitwise those of a fresh :class:`_Expansion`).
        """
        g = self.g
        n = g.n_nodes
        n_edges = len(g.ei)
        self.y = labels
        labels_n = labels * n  # row offsets of the labels in the flattened (L, S) arrays
        y_v = labels_n[g.v]  # of each directed edge's target: (y_j, then y_i) times S
        self.same = y_v[:n_edges] == y_v[n_edges:]
        self.pair_w = np.where(self.same, g.w, g.half_w)
        # O[u] / 2: half the weight of u's neighbours with another label (summed directly,
        # not as deg - N[y], so that it is exactly 0 where all neighbours agree)
        half_other = np.where(self.same, 0.0, g.half_w)
        self.half_other = np.bincount(g.u, np.concatenate((half_other, half_other)), minlength=n)
        # N[l, u] / 2: half the weight of u's neighbours labelled l, one bincount over the
        # directed edges u -> v
        y_v += g.u
        self.half_n = np.bincount(y_v, g.half_w2, minlength=self.n_labels * n).reshape(
            self.n_labels, n
        )
        if switched is None:
            labels_n += self.nodes  # (y_u, u) in the flattened (L, S) arrays
            self.s_cur = self.s_t.ravel()[labels_n]
            self.abs_cur = self.abs_t.ravel()[labels_n]
        else:
            x, alpha = switched
            np.copyto(self.s_cur, self.s_t[alpha], where=x)
            np.copyto(self.abs_cur, self.abs_t[alpha], where=x)

    def problem(self, alpha: int):
        """``(active (S,), d (S,), pair_w (E,))`` of the move ``alpha``.

        ``d[s]`` is the extra cost of switching s (0 where not active), ``pair_w[e]`` the cost
        of cutting edge e (0 unless both ends are active).
        """
        g = self.g
        active = self.y != alpha
        edge = self.half_other + self.half_n[alpha]
        f_v = self.forbidden_v.get(alpha)
        if f_v is not None:
            active &= self.allowed_t[alpha]
            same_v = np.concatenate((self.same, self.same)) & f_v
            edge -= self.half_f[alpha]
            edge -= np.bincount(g.u, g.half_w2 * same_v, minlength=g.n_nodes)
        d = self.s_cur - self.s_t[alpha]  # +inf where alpha is forbidden, masked below
        d -= edge
        d = np.where(active, d, 0.0)
        pair_w = self.pair_w * (active[g.ei] & active[g.ej])
        return active, d, pair_w

    def move(self, alpha: int) -> tuple[np.ndarray, float] | None:
        """The move's cut: ``(switch (S,) bool, excess)``, or None if no node switches.

        The cut is the max-flow's minimal one (Boykov-Kolmogorov leaves a node that no
        residual path joins to the sink on the source side: x = 0). ``excess`` is the
        move's gain on (1) minus its tie tolerance, with an exact sign (:meth:`excess`), or,
        when :meth:`trim`'s bound already shows the gain beyond the tolerance, that bound's
        positive margin; the run accepts the move iff ``excess > 0``. When no node has ``d <
        0``, ``B(x) >= 0 = B(0)`` for every x and the max-flow is skipped: no move gains.
        """
        active, d, pair_w = self.problem(alpha)
        if not np.count_nonzero(d < 0.0):
            return None
        g = self.g
        if self.solver is solve_binary_pymaxflow:
            # an inactive node has no terminal edge and only zero-capacity pair edges, which
            # Boykov-Kolmogorov never traverses: it stays free, on the source side (x = 0)
            x = _pymaxflow_cut(d, self.zeros, g.ei32, g.ej32, pair_w[g.flow_order])
        else:
            x = self.solver(self.zeros, d, g.ei, g.ej, pair_w)
            x &= active  # scipy puts nodes unreachable from the source on the sink side
        if not np.count_nonzero(x):
            return None
        if self.tie_rtol > 0.0:
            trimmed, margin = self._trim(x, alpha, d, pair_w)
            if trimmed is None:
                return None
            if margin > 0.0:
                return trimmed, margin
            x = trimmed
        return x, self.excess(x, alpha)

    def trim_problem(self, x: np.ndarray, alpha: int, d: np.ndarray, pair_w: np.ndarray):
        """The binary problem (2) of :meth:`trim` on the switching nodes ``x``:
        ``(nodes, own (n,), charge (n,), inner (k,))`` with ``own`` the uncharged cost of
        switching each node with every node outside ``x`` kept (``d`` plus its pair edges to
        kept nodes), ``inner`` the edges between two switching nodes.

        The charge is ``tie_rtol * (|s[s, y_s]| + |s[s, alpha]| + its edge weights)``, 0 where
        ``own = 0``: such a node (equal scores, edge terms that cancel) has no terminal edge and
        switches only for its pair edges inside ``x``; a charge there would be a new tiny
        terminal capacity that the max-flow must route node by node (the charge on every node
        made the cuts 10-100x slower on tie-heavy grids)."""
        g = self.g
        xi, xj = x[g.ei], x[g.ej]
        nodes, own, raw = self._own(x, xi, xj, alpha, d, pair_w)
        inner = (xi & xj).nonzero()[0]
        return nodes, own, np.where(own != 0.0, self.tie_rtol * raw, 0.0), inner

    def _own(
        self,
        x: np.ndarray,
        xi: np.ndarray,
        xj: np.ndarray,
        alpha: int,
        d: np.ndarray,
        pair_w: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(nodes, own, raw)`` of :meth:`trim_problem`: the switching nodes, their uncharged
        cost ``own`` and their magnitude ``raw = |s[s, y_s]| + |s[s, alpha]| + deg_w(s)`` (the
        charge is ``tie_rtol * raw`` where ``own != 0``); ``xi, xj = x[ei], x[ej]``."""
        g = self.g
        nodes = x.nonzero()[0]
        # an edge from a switching node to a kept one is cut when the node switches
        cut_w = pair_w * (xi != xj)
        cut = np.bincount(g.ei, cut_w * xi, minlength=g.n_nodes)
        cut += np.bincount(g.ej, cut_w * xj, minlength=g.n_nodes)
        own = d + cut  # (cut is int64 when there are no edges)
        raw = self.abs_cur + self.abs_t[alpha]
        raw += g.deg_w
        return nodes, own[nodes], raw[nodes]

    def trim(self, x: np.ndarray, alpha: int, d: np.ndarray, pair_w: np.ndarray) -> np.ndarray:
        """The tie rule of the cut: of the nodes ``x`` that switch, those that still switch when
        switching costs the tie charge (:meth:`trim_problem`) more.

        Of several (near-)optimal cuts -- whose order round-off decides when a set of nodes
        ties in exact arithmetic -- this keeps the one switching only nodes with a clear gain.
        With ``B`` submodular and the charge ``c >= 0`` modular, the minimal minimiser of ``B +
        c`` lies inside the minimal minimiser ``X`` of ``B`` (for ``Y`` that of ``B + c``:
        ``B(X & Y) <= B(Y)`` by submodularity and the optimality of ``X``, and ``c(X & Y) <=
        c(Y)``, so ``X & Y`` is optimal for ``B + c`` too). So the charge needs to be put
        only on ``X``, after the uncharged max-flow: the subgraph of ``X`` is solved with every
        other node kept. (Resuming the move's own max-flow from its search trees with the
        charges added, PyMaxflow's ``maxflow(reuse_trees=True)``, measured 3x slower: each
        charged node without a sink edge becomes a source root deep inside the sink tree.)

        The subgraph's max-flow is skipped where its cut is known without one: when no node
        is charged (``x`` itself), when no node has a negative charged cost (no node), and
        when every node has one: with no source capacity there is no augmenting path, and
        every node keeps its sink edge, so every node is on the sink side (all of ``x``; the
        scipy backend's trivial cut too); with no edge inside ``x`` (PyMaxflow), each node is on
        the sink side iff its charged cost is negative. These are the cuts the max-flow returns,
        with no arithmetic involved.
        """
        out, _ = self._trim(x, alpha, d, pair_w)
        return np.zeros_like(x) if out is None else out

    def _trim(
        self, x: np.ndarray, alpha: int, d: np.ndarray, pair_w: np.ndarray
    ) -> tuple[np.ndarray | None, float]:
        """:meth:`trim` with its acceptance bound: ``(switch or None if none, margin)``.

        ``margin > 0`` proves the move's :meth:`excess` positive, so the run accepts it
        without computing that: when the trim keeps all of ``x``, ``sum own`` over ``x`` is
        the binary energy ``B(x)``, which is minus the move's gain on (1) in exact arithmetic
        (each pair edge cut by ``x`` has one end in ``x``, counted once), and ``sum raw`` over
        ``x`` bounds the excess' ``scale`` (the edges at switched nodes are counted at least
        once). With ``gain_eps`` the round-off allowance of that sum (:func:`_gain_eps`),
        ``-sum own > (tie_rtol (1 + 1e-9) + gain_eps) sum raw`` gives ``gain > tie_rtol *
        scale`` exactly, the excess' own test. ``margin = 0`` where the bound does not decide
        (the excess is then computed), and always when the trim removes nodes.
        """
        g = self.g
        xi, xj = x[g.ei], x[g.ej]
        nodes, own, raw = self._own(x, xi, xj, alpha, d, pair_w)
        charge = np.where(own != 0.0, self.tie_rtol * raw, 0.0)
        if not np.count_nonzero(charge):
            return x, 0.0  # nothing charged: x is the trimmed cut (the excess decides)
        cost1 = own + charge
        negative = cost1 < 0.0
        n_neg = np.count_nonzero(negative)
        n = len(nodes)
        if n_neg == 0:
            return None, 0.0
        if n_neg < n:
            inner = (xi & xj).nonzero()[0]
            if self.solver is solve_binary_pymaxflow and not len(inner):
                sub = negative  # isolated nodes: a sink edge iff cost1 < 0
            elif self.solver is solve_binary_pymaxflow:
                local = self._local  # the local index of each node of x (stale elsewhere)
                local[nodes] = g.nodes32[:n]
                sub = _pymaxflow_cut(
                    cost1, np.zeros(n), local[g.ei[inner]], local[g.ej[inner]], pair_w[inner]
                )
            else:
                local64 = np.cumsum(x) - 1
                li, lj = local64[g.ei[inner]], local64[g.ej[inner]]
                sub = self.solver(np.zeros(n), cost1, li, lj, pair_w[inner])
            n_sub = np.count_nonzero(sub)
            if n_sub < n:
                if not n_sub:
                    return None, 0.0
                out = np.zeros_like(x)
                out[nodes[sub]] = True
                return out, 0.0
        total = float(np.add.reduce(raw))
        margin = -float(np.add.reduce(own)) - (self.tie_rtol * (1.0 + 1e-9) + g.gain_eps) * total
        return x, max(margin, 0.0)

    def excess(self, x: np.ndarray, alpha: int) -> float:
        """``gain - tie_rtol * scale`` of switching the nodes ``x`` to ``alpha``, exact sign.

        ``gain = sum_{s in x} (s[s, alpha] - s[s, y_s]) + sum_e w_e ([z_i == z_j] - [y_i ==
        y_j])`` is the change of (1), computed directly from the scores and weights (never as
        a difference of two totals of (1), nor from the flow value, whose round-off grows
        with the number of augmentations); ``scale`` is the magnitude of its terms, ``sum_{s
        in x} (|s[s, alpha]| + |s[s, y_s]|) + sum_e w_e`` over the edges at switched nodes.
        A move must gain more than ``tie_rtol`` times its own terms: a labelling that ties
        with the current one in exact arithmetic, but wins by round-off, is not taken (a set
        of nodes whose scores and weights cancel exactly, e.g.), and each accepted move
        raises (1) by a positive amount, so the run cannot cycle. Where the float sum is
        within a safe bound of its rounding error (``64 eps scale``; numpy's pairwise
        summation errs by ``O(log n) eps scale``), it is recomputed by :func:`math.fsum`,
        which rounds the exact sum of the float terms once: the sign is exact.
        """
        g = self.g
        nodes = np.flatnonzero(x)
        s_new = self.s_t[alpha][nodes]
        s_old = self.s_cur[nodes]
        touched = np.flatnonzero(x[g.ei] | x[g.ej])
        ti, tj = g.ei[touched], g.ej[touched]
        z_i = np.where(x[ti], alpha, self.y[ti])
        z_j = np.where(x[tj], alpha, self.y[tj])
        sign = (z_i == z_j).astype(np.float64) - self.same[touched]
        w_terms = g.w[touched] * sign
        scale = float(np.abs(s_new).sum() + np.abs(s_old).sum() + g.w[touched].sum())
        tol = self.tie_rtol * scale
        value = float((s_new - s_old).sum() + w_terms.sum()) - tol
        if abs(value) > 64.0 * np.finfo(np.float64).eps * scale:
            return value
        terms = np.concatenate((s_new, -s_old, w_terms, [-tol])).tolist()
        return math.fsum(terms)


def _pymaxflow_cut(
    cost1: np.ndarray,
    zeros: np.ndarray,
    pair_i: np.ndarray,
    pair_j: np.ndarray,
    pair_w: np.ndarray,
) -> np.ndarray:
    """:func:`solve_binary_pymaxflow` with ``cost0 = 0`` on validated contiguous input.

    Returns the minimising ``x`` (n,) bool. The terminal weights are passed signed (source
    ``cost1``, sink 0; Kolmogorov's ``add_tweights`` accepts negative weights and counts their
    minimum in the flow); a node with ``cost1 = 0`` gets no terminal edge. ``pair_i``,
    ``pair_j`` are uint32 node indices in ``[0, n)``: PyMaxflow's unchecked ``_add_edges``
    (the loop behind ``add_edges``, without its per-call bounds checks) is used when present,
    the public ``add_edges`` otherwise.
    """
    graph_type = _maxflow_graph_type()
    n = len(cost1)
    graph = graph_type(n, len(pair_w))
    nodes = graph.add_nodes(n)
    if len(pair_w):
        if _ADD_EDGES is None:  # pragma: no cover - PyMaxflow without the private loop
            graph.add_edges(pair_i.astype(np.int64), pair_j.astype(np.int64), pair_w, pair_w)
        else:
            _ADD_EDGES(graph, pair_i, pair_j, pair_w, pair_w)
    graph.add_grid_tedges(nodes, cost1, zeros)
    graph.maxflow()
    return np.asarray(graph.get_grid_segments(nodes), dtype=bool)


_ADD_EDGES: Callable | None = None  # PyMaxflow's unchecked edge loop, once imported
_GRAPH_TYPE: type | None = None


def _maxflow_graph_type() -> type:
    """PyMaxflow's float graph class, imported on first use (PyMaxflow is GPL; it is
    imported only when this backend is used)."""
    global _GRAPH_TYPE, _ADD_EDGES
    if _GRAPH_TYPE is None:
        import maxflow

        _ADD_EDGES = getattr(maxflow.GraphFloat, "_add_edges", None)
        _GRAPH_TYPE = maxflow.GraphFloat
    return _GRAPH_TYPE


def _expansion_binary_problem(
    scores: np.ndarray, edges: np.ndarray, w: np.ndarray, labels: np.ndarray, alpha: int
):
    """The binary problem (2) that :class:`_Expansion` solves for one move, compacted.

    Returns:
        ``(active_nodes, cost0, cost1, pair_i, pair_j, pair_w)`` with ``cost0 = 0``, of the
        scores as given (no tie merging), pair indices local to ``active_nodes``.
    """
    g = _Graph.of(len(labels), edges, w)
    ex = _Expansion(scores, g, labels, solve_binary_pymaxflow)
    active, d, pair_w = ex.problem(alpha)
    local = np.cumsum(active) - 1
    both = active[g.ei] & active[g.ej]
    nodes = np.flatnonzero(active)
    return (
        nodes,
        np.zeros(len(nodes)),
        d[nodes],
        local[g.ei[both]],
        local[g.ej[both]],
        pair_w[both],
    )


def _merge_ties(scores: np.ndarray, tie_rtol: float) -> np.ndarray:
    """(S, L) scores with each node's near-equal scores made exactly equal: the exact tie rule.

    Per row, in decreasing order, a score ``v`` within ``tie_rtol * (|lead| + |v|)`` of the
    group's lead (its largest score) joins the group and takes the lead's value; the first
    score outside starts the next group. Scores that tie in exact arithmetic but differ by
    round-off (a few ulps) therefore become bitwise equal, so that which of them a move
    prefers no longer depends on the round-off: the moves see an exact tie, and an exact tie
    never pays (a move is accepted only for a strictly positive exact gain). Each score moves
    by at most ``tie_rtol (|lead| + |v|)``. ``-inf`` stays ``-inf``; ``tie_rtol = 0`` returns
    ``scores`` itself. Returns a new array only when something was merged.
    """
    if tie_rtol == 0.0 or scores.shape[1] < 2:
        return scores
    # Quick exact test first: while nothing has merged, each group's lead is the score just
    # above (the lead is replaced by every score that neither ties nor equals it), so the
    # first merge of a row joins two neighbours in its sorted order; no such pair, no merge.
    srt = np.sort(scores, axis=1)
    hi, lo = srt[:, 1:], srt[:, :-1]
    if np.count_nonzero(srt[:, 0] == -np.inf):  # (sorted first)
        with np.errstate(invalid="ignore"):  # -inf - -inf: never a tie
            near = hi - lo <= tie_rtol * (np.abs(hi) + np.abs(lo))
        near &= lo > -np.inf
    else:
        near = hi - lo <= tie_rtol * (np.abs(hi) + np.abs(lo))
    near &= lo != hi
    if not np.count_nonzero(near):
        return scores
    order = np.argsort(-scores, axis=1, kind="stable")
    ranked = np.take_along_axis(scores, order, axis=1)
    lead = ranked[:, 0].copy()
    merged = ranked.copy()
    any_merged = False
    with np.errstate(invalid="ignore"):  # -inf - -inf: never a tie
        for k in range(1, scores.shape[1]):
            v = ranked[:, k]
            tie = (lead - v <= tie_rtol * (np.abs(lead) + np.abs(v))) & (v > -np.inf)
            tie &= v != lead
            if tie.any():
                any_merged = True
                merged[tie, k] = lead[tie]
            lead = np.where(tie | (v == lead), lead, v)
    if not any_merged:
        return scores
    out = np.empty_like(scores)
    np.put_along_axis(out, order, merged, axis=1)
    return out


def _tied_argmax(scores: np.ndarray, tie_rtol: float) -> np.ndarray:
    """(S,) the lowest label within ``tie_rtol * (|max| + |score|)`` of each row's maximum."""
    top = scores.max(axis=1, keepdims=True)
    finite = np.isfinite(scores)
    mag = np.where(finite, np.abs(scores), 0.0)
    near = finite & (scores >= top - tie_rtol * (np.abs(top) + mag))
    return np.argmax(near, axis=1).astype(np.int64)


def _check_tie_rtol(tie_rtol: Any) -> float:
    if (
        isinstance(tie_rtol, bool)
        or not isinstance(tie_rtol, (int, float, np.floating, np.integer))
        or not 0.0 <= float(tie_rtol) < 1e-3
    ):
        raise ValueError(f"tie_rtol must be a float in [0, 1e-3), got {tie_rtol!r}")
    return float(tie_rtol)


def check_alpha_expansion_options(
    backend: Any = "pymaxflow", max_cycles: Any = 100, tie_rtol: Any = DEFAULT_TIE_RTOL
) -> tuple[str, int, float]:
    """Validates the options of :func:`alpha_expansion` without solving anything, so a caller
    that stores them (a planner's constructor, a config) can fail at once rather than at its
    first solve.

    Returns:
        ``(backend, max_cycles, tie_rtol)`` normalised (``max_cycles`` an int, ``tie_rtol`` a
        float).

    Raises:
        ValueError: naming the option: an unknown backend (listing :data:`BACKENDS`), a
            ``max_cycles`` that is not an integer >= 1, a ``tie_rtol`` outside ``[0, 1e-3)``.

    Example:
        >>> check_alpha_expansion_options("scipy", 5.0)
        ('scipy', 5, 1e-11)
    """
    _check_backend(backend)
    return backend, check_positive_int("max_cycles", max_cycles), _check_tie_rtol(tie_rtol)


# Largest problem magnitude (sum of per-node max |score| plus the weights) the moves accept:
# every partial sum of a move's terms then stays below the float64 maximum.
_MAX_MAGNITUDE = np.finfo(np.float64).max / 16


def _check_magnitude(scores: np.ndarray, w: np.ndarray) -> None:
    with np.errstate(over="ignore"):
        # cheap bound first: S * max |finite score| + sum(w)
        top = max(float(scores.max()), -float(scores.min(initial=0.0, where=scores > -np.inf)))
        if len(scores) * top + float(w.sum()) <= _MAX_MAGNITUDE:
            return
        finite = np.where(np.isfinite(scores), np.abs(scores), 0.0)
        mag = float(finite.max(axis=1).sum() + w.sum())
    if not mag <= _MAX_MAGNITUDE:
        raise ValueError(
            f"scores and edge_weights must be within the float64 range: the sum of each node's "
            f"largest |score| plus all edge weights is {mag:.3g}, above {_MAX_MAGNITUDE:.3g}; "
            f"rescale the problem"
        )


def expansion_move(
    scores: Any,
    edges: Any,
    edge_weights: Any,
    labels: Any,
    alpha: int,
    backend: str = "pymaxflow",
    tie_rtol: float = DEFAULT_TIE_RTOL,
) -> np.ndarray:
    """Computes one optimal alpha-expansion move (BVZ 2001, section 4).

    Among all labellings ``z`` with ``z_s in {labels[s], alpha}`` and ``z_s = labels[s]``
    wherever alpha is forbidden, returns one maximising (1) (up to float round-off for
    ``"pymaxflow"``, within the bound of :func:`solve_binary_scipy` for ``"scipy"``) for the
    scores with their near-ties merged (:func:`_merge_ties`: a node's scores within
    ``tie_rtol * (|a| + |b|)`` of each other count as equal), up to the tie charge of the
    switching nodes (see :func:`alpha_expansion`, points (b) and (c)): near-ties keep the
    current label. The move is not filtered: it may equal ``labels``, or gain nothing.

    Args:
        scores: (S, L) float array or tensor; ``-inf`` marks a forbidden label.
        edges: (E, 2) integer array, each undirected edge once, no self-loops.
        edge_weights: (E,) non-negative finite weights.
        labels: (S,) current labels, all allowed.
        alpha: the expanding label in ``[0, L)``.
        backend: ``"pymaxflow"`` or ``"scipy"``.
        tie_rtol: relative tie tolerance of the scores in ``[0, 1e-3)``; 0 disables merging.

    Returns:
        (S,) int64 labels after the move.

    Raises:
        ValueError: on malformed arguments, negative edge weights or magnitudes beyond
            the float64 range.
    """
    s = _check_scores(scores, need_finite_row=True)
    e, w = _check_edges(edges, edge_weights, s.shape[0], allow_negative=False)
    y = _check_labels(labels, s, "labels", require_valid=True)
    solver = _check_backend(backend)
    tie_rtol = _check_tie_rtol(tie_rtol)
    if isinstance(alpha, bool) or not isinstance(alpha, (int, np.integer)):
        raise ValueError(f"alpha must be an integer label, got {alpha!r}")  # noqa: TRY004
    if not 0 <= alpha < s.shape[1]:
        raise ValueError(f"alpha must be a label in [0, {s.shape[1]}), got {alpha}")
    _check_magnitude(s, w)
    s = _merge_ties(s, tie_rtol)
    moved = _Expansion(s, _Graph.of(len(y), e, w), y.copy(), solver, tie_rtol).move(int(alpha))
    if moved is not None:
        y[moved[0]] = alpha
    return y


def alpha_expansion(
    scores: Any,
    edges: Any,
    edge_weights: Any,
    init: Any = None,
    backend: str = "pymaxflow",
    max_cycles: int = 100,
    tie_rtol: float = DEFAULT_TIE_RTOL,
) -> np.ndarray:
    """Maximises the Potts objective (1) by alpha-expansion (BVZ 2001, Fig. 1).

    Starting from ``init``, cycles over the labels ``alpha = 0, ..., L - 1`` and
    applies the optimal expansion move of each (see :func:`expansion_move`) when it
    strictly raises (1). Stops when L consecutive moves -- a full cycle -- bring no
    improvement, or after ``max_cycles`` cycles. Forbidden (``-inf``) labels are
    never taken. At convergence the result is within the Potts factor 2 of the
    optimum: with the non-negative cost ``D_s(l) = max_l' scores[s, l'] - scores[s, l]``
    and ``V(y) = sum_e w_e [y_i != y_j]``, ``D(y) + V(y) <= D(y*) + 2 V(y*)``
    (BVZ Theorem 6.1); with two labels it is exactly optimal.

    Ties and round-off: (a) in the labels, each node's scores within ``tie_rtol * (|a| +
    |b|)`` of each other are made exactly equal (:func:`_merge_ties`), so scores that tie in
    exact arithmetic but differ by a few ulps are exact ties whatever the round-off. (b) Each
    move's max-flow is solved without any tie term, so it costs what PyMaxflow's own loop pays;
    of its optimal cuts the max-flow's minimal one is taken. (c) That cut is re-solved on the
    subgraph of its switching nodes with a tie charge of ``tie_rtol * (|score(current)| +
    |score(alpha)| + edge weights)`` on each of them that has a terminal edge
    (:meth:`_Expansion.trim`; equal to the charged cut of the whole graph, by submodularity):
    of several near-optimal cuts, round-off no longer decides which is returned. (d) A move is
    accepted only if its gain -- summed over the nodes it switches and the edges it changes,
    never a difference of two totals of (1) nor the flow value -- exceeds ``tie_rtol`` times
    those terms, with an exact sign (:meth:`_Expansion.excess`; skipped where a bound from the
    trim's own sums already proves it, :meth:`_Expansion._trim`). Every accepted move
    therefore raises (1) of the merged scores by a positive amount: the run cannot cycle. The
    tolerances are scaled to each node's and move's own terms, so one huge score elsewhere
    does not hide an O(1) improvement, and the result does not jump when the inputs move by a
    few ulps. The optimality statements above hold up to these tolerances (at most
    ``tie_rtol`` of the magnitude of the terms involved).

    Args:
        scores: (S, L) float array or tensor, ``scores[s, l]`` the node potential
            (in SAL: ``Q^t(s, a)``); ``-inf`` forbids label l at node s; every row
            needs a finite entry.
        edges: (E, 2) integer array of a general graph, each undirected edge once,
            no self-loops.
        edge_weights: (E,) non-negative finite weights (in SAL: ``R_beta`` of the edge).
        init: optional (S,) allowed labels; default the per-node argmax of scores (the lowest
            label within the tie tolerance of the maximum).
        backend: min-cut backend, ``"pymaxflow"`` (float, exact; GPL) or
            ``"scipy"`` (integer capacities, see :func:`solve_binary_scipy`).
        max_cycles: maximum number of passes over all labels.
        tie_rtol: relative tie tolerance of each node's scores in ``[0, 1e-3)``; 0 disables
            merging: exact ties are then the bitwise-equal scores only, and which of two
            ulp-apart scores wins depends on their round-off (the run still cannot cycle).

    Returns:
        (S,) int64 labels.

    Raises:
        ValueError: on malformed shapes or values (NaN or +inf scores, a row with
            no allowed label, out-of-range edges, self-loops, repeated edges,
            negative weights, forbidden init labels, unknown backend, magnitudes
            beyond the float64 range, ...).
    """
    s = _check_scores(scores, need_finite_row=True)
    graph = PottsGraph(s.shape[0], edges, edge_weights)
    return graph._alpha_expansion(s, init, backend, max_cycles, tie_rtol)  # noqa: SLF001 (same module)


class PottsGraph:
    """The edges and weights of a Potts problem (1), validated once for many score matrices.

    Algorithm 2 solves one problem (1) per time step on the same graph; preparing it once
    keeps the edge validation and the edge index arrays out of the per-step work.

    Args:
        n_nodes: S >= 1.
        edges: (E, 2) integer array, each undirected edge once, no self-loops.
        edge_weights: (E,) non-negative finite weights.

    Raises:
        ValueError: as :func:`alpha_expansion` for malformed edges or weights.
    """

    def __init__(self, n_nodes: int, edges: Any, edge_weights: Any) -> None:
        self.n_nodes = check_positive_int("n_nodes", n_nodes)
        self.edges, self.edge_weights = _check_edges(
            edges, edge_weights, self.n_nodes, allow_negative=False
        )
        self._graph = _Graph.of(self.n_nodes, self.edges, self.edge_weights)
        self._weight_sum = float(self.edge_weights.sum())

    def __repr__(self) -> str:
        return f"PottsGraph(n_nodes={self.n_nodes}, num_edges={len(self.edges)})"

    def alpha_expansion(
        self,
        scores: Any,
        init: Any = None,
        backend: str = "pymaxflow",
        max_cycles: int = 100,
        tie_rtol: float = DEFAULT_TIE_RTOL,
    ) -> np.ndarray:
        """:func:`alpha_expansion` of ``scores`` (S, L) on this graph (same arguments)."""
        s = _check_scores(scores, need_finite_row=True)
        if s.shape[0] != self.n_nodes:
            raise ValueError(
                f"scores must have shape (S, L) with S = {self.n_nodes} (the graph's nodes), "
                f"got shape {s.shape}"
            )
        return self._alpha_expansion(s, init, backend, max_cycles, tie_rtol)

    def _alpha_expansion_trusted(
        self,
        s: np.ndarray,
        init: np.ndarray,
        solver: BinarySolver,
        max_cycles: int,
        tie_rtol: float,
    ) -> np.ndarray:
        """:meth:`alpha_expansion` for a caller that built its input itself (Algorithm 2's
        steps): ``s`` float64 (S, L) with an allowed label in every row, ``init`` (S,) int
        allowed labels (updated in place), options validated. The scores are re-validated in
        full only when they are not all finite or come near the float64 range."""
        if not len(s) * float(np.abs(s).max()) + self._weight_sum <= _MAX_MAGNITUDE:
            s = _check_scores(s, need_finite_row=True)
            _check_magnitude(s, self.edge_weights)
        return _run_expansion(
            _merge_ties(s, tie_rtol), self._graph, init, solver, max_cycles, tie_rtol
        )

    def _alpha_expansion(self, s, init, backend, max_cycles, tie_rtol) -> np.ndarray:
        solver = _check_backend(backend)
        max_cycles, tie_rtol = check_alpha_expansion_options(
            max_cycles=max_cycles, tie_rtol=tie_rtol
        )[1:]
        _check_magnitude(s, self.edge_weights)
        if init is None:
            y = _tied_argmax(s, tie_rtol)
        else:
            y = _check_labels(init, s, "init", require_valid=True)
        return _run_expansion(
            _merge_ties(s, tie_rtol), self._graph, y, solver, max_cycles, tie_rtol
        )


def _run_expansion(
    s: np.ndarray,
    g: _Graph,
    y: np.ndarray,
    solver: BinarySolver,
    max_cycles: int,
    tie_rtol: float,
) -> np.ndarray:
    """The cycle of :func:`alpha_expansion` on validated, tie-merged input; ``y`` is updated
    in place. A move is accepted iff its gain exceeds ``tie_rtol`` times its terms (exact
    sign), so (1) strictly increases and no labelling repeats."""
    ex = _Expansion(s, g, y, solver, tie_rtol)
    n_labels = s.shape[1]
    debug = logger.isEnabledFor(logging.DEBUG)
    stale = 0  # consecutive moves without improvement
    for cycle in range(max_cycles):
        for alpha in range(n_labels):
            moved = ex.move(alpha)
            if moved is not None and moved[1] > 0.0:
                switch, gain = moved  # gain: beyond the tie tolerance
                if debug:
                    logger.debug(
                        "cycle %d alpha %d: %d node(s) switch, gain %.9g",
                        cycle,
                        alpha,
                        int(switch.sum()),
                        gain,
                    )
                y[switch] = alpha
                ex.set_labels(y, (switch, alpha))
                stale = 1  # re-expanding alpha right away cannot help
            else:
                stale += 1
            if stale >= n_labels:
                logger.debug("alpha-expansion converged after %d cycle(s)", cycle + 1)
                return y
    logger.info("alpha-expansion stopped at max_cycles=%d", max_cycles)
    return y


# --------------------------------------------------------------------------- #
# Baselines and ground truth                                                  #
# --------------------------------------------------------------------------- #
def _greedy_colouring(n_nodes: int, edges: np.ndarray) -> list[np.ndarray]:
    """Splits the nodes into independent sets by first-fit colouring in index order."""
    ends = np.concatenate([edges[:, 0], edges[:, 1]])
    order = np.argsort(ends, kind="stable")
    neighbours = np.concatenate([edges[:, 1], edges[:, 0]])[order]
    indptr = np.concatenate([[0], np.cumsum(np.bincount(ends, minlength=n_nodes))])
    colour = np.full(n_nodes, -1, dtype=np.int64)
    for node in range(n_nodes):
        used = set(colour[neighbours[indptr[node] : indptr[node + 1]]].tolist())
        c = 0
        while c in used:
            c += 1
        colour[node] = c
    return [np.flatnonzero(colour == c) for c in range(colour.max() + 1)]


def icm(
    scores: Any,
    edges: Any,
    edge_weights: Any,
    init: Any = None,
    max_iters: int = 100,
) -> np.ndarray:
    """Maximises (1) by iterated conditional modes (Besag 1986).

    Each node in turn takes the label maximising its local score
    ``scores[s, l] + sum_{e = (s, t)} w_e [y_t == l]`` given its neighbours, moving
    only on a strict improvement, so (1) never decreases. A sweep updates one
    independent set of a greedy graph colouring at a time (vectorised, and equal
    to a sequential sweep in colour order); the result is deterministic. Stops
    after a sweep without change or after ``max_iters`` sweeps.

    Args:
        scores: (S, L) float array or tensor; ``-inf`` forbids a label.
        edges: (E, 2) integer array, each undirected edge once, no self-loops.
        edge_weights: (E,) non-negative finite weights.
        init: optional (S,) allowed labels; default the per-node argmax.
        max_iters: maximum number of sweeps.

    Returns:
        (S,) int64 labels, a local optimum w.r.t. single-node changes unless
        ``max_iters`` was reached.

    Raises:
        ValueError: on malformed arguments.
    """
    s = _check_scores(scores, need_finite_row=True)
    e, w = _check_edges(edges, edge_weights, s.shape[0], allow_negative=False)
    max_iters = check_positive_int("max_iters", max_iters)
    y = (
        np.argmax(s, axis=1).astype(np.int64)
        if init is None
        else _check_labels(init, s, "init", require_valid=True)
    )
    n_nodes, n_labels = s.shape
    classes = []
    for members in _greedy_colouring(n_nodes, e):
        in_class = np.zeros(n_nodes, dtype=bool)
        in_class[members] = True
        local = np.full(n_nodes, -1, dtype=np.int64)
        local[members] = np.arange(len(members))
        first, second = in_class[e[:, 0]], in_class[e[:, 1]]
        owner = np.concatenate([local[e[first, 0]], local[e[second, 1]]])
        neighbour = np.concatenate([e[first, 1], e[second, 0]])
        weight = np.concatenate([w[first], w[second]])
        classes.append((members, owner, neighbour, weight))

    for sweep in range(max_iters):
        changed = 0
        for members, owner, neighbour, weight in classes:
            k = len(members)
            agree = np.bincount(owner * n_labels + y[neighbour], weight, minlength=k * n_labels)
            local_scores = s[members] + agree.reshape(k, n_labels)
            best = np.argmax(local_scores, axis=1)
            rows = np.arange(k)
            move = local_scores[rows, best] > local_scores[rows, y[members]]
            y[members[move]] = best[move]
            changed += int(move.sum())
        logger.debug("icm sweep %d: %d node(s) changed", sweep, changed)
        if changed == 0:
            break
    return y


def exact_map(
    scores: Any,
    edges: Any,
    edge_weights: Any,
    max_labellings: int = 2**16,
) -> np.ndarray:
    """Finds a global maximiser of (1) by enumerating every allowed labelling.

    Only labels with finite scores are enumerated, so the cost is
    ``prod_s #{allowed labels at s}``; ties go to the first labelling in mixed-radix
    order (node 0 the slowest digit). Edge weights of any sign are accepted, since
    enumeration does not need submodularity. Meant as ground truth for tests.

    Args:
        scores: (S, L) float array or tensor; ``-inf`` forbids a label.
        edges: (E, 2) integer array, each undirected edge once, no self-loops.
        edge_weights: (E,) finite weights.
        max_labellings: refuse problems with more allowed labellings than this.

    Returns:
        (S,) int64 labels of a global maximum.

    Raises:
        ValueError: on malformed arguments, or if the problem has more than
            ``max_labellings`` allowed labellings.
    """
    s = _check_scores(scores, need_finite_row=True)
    e, w = _check_edges(edges, edge_weights, s.shape[0], allow_negative=True)
    max_labellings = check_positive_int("max_labellings", max_labellings)
    allowed = [np.flatnonzero(np.isfinite(row)) for row in s]
    count = math.prod(len(a) for a in allowed)
    if count > max_labellings:
        raise ValueError(
            f"exact_map would enumerate {count} labellings of {s.shape[0]} nodes, more "
            f"than max_labellings={max_labellings}"
        )
    codes = np.arange(count, dtype=np.int64)
    ys = np.empty((count, s.shape[0]), dtype=np.int64)
    stride = count
    for node, a in enumerate(allowed):
        stride //= len(a)
        ys[:, node] = a[(codes // stride) % len(a)]
    values = s[np.arange(s.shape[0]), ys].sum(axis=1)
    values = values + (ys[:, e[:, 0]] == ys[:, e[:, 1]]).astype(np.float64) @ w
    return ys[int(np.argmax(values))]
