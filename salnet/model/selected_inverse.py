"""Selected entries of the inverse of a sparse matrix, exactly, without forming the inverse.

The discounted one-state likelihood (paper Eq. 3 with the one-state set of section 3.5) needs,
for every deviation ``(s, a')``, the Sherman-Morrison denominator
``1 - gamma (T(s, a') - T(s, pi(s))) . M[:, s]`` with ``M = (I - gamma P_pi)^-1``: only the
entries ``M[s'', s]`` for ``s''`` a successor of ``s``. :func:`inverse_entries` returns such a
list of entries of ``A^-1`` for a sparse non-singular ``A`` by one of

* ``"levels"``: *block-tridiagonal selected inversion*. The states are ordered by breadth-first
  levels of the symmetrised pattern of ``A`` plus the requested entries (from a
  pseudo-peripheral state of each connected component), which makes ``A`` block tridiagonal,
  ``A[l, l']`` = 0 for ``|l - l'| > 1``, and puts every requested entry in a diagonal or first
  off-diagonal block. The recursion (the "recursive Green's function" algorithm; block
  Gaussian elimination forward, then the Takahashi-type backward sweep)

      g_0 = A_00^-1,   g_l = (A_ll - A_{l,l-1} g_{l-1} A_{l-1,l})^-1
      G_LL = g_L,      G_{l,l+1} = -g_l A_{l,l+1} G_{l+1,l+1},
                       G_{l+1,l} = -G_{l+1,l+1} A_{l+1,l} g_l,
                       G_ll = g_l - g_l A_{l,l+1} G_{l+1,l}

  gives exactly those blocks of ``G = A^-1`` with dense BLAS-3 work ``O(sum_l w_l^3)`` and memory
  ``O(sum_l w_l^2)`` for level widths ``w_l`` (a ``n x n`` grid: ``O(n^4)`` time, ``O(n^3)``
  memory, against ``O(n^6)`` / ``O(n^4)`` for the dense inverse). Stable for the diagonally
  dominant ``I - gamma P`` (every Schur complement stays diagonally dominant).
* ``"columns"``: one sparse LU (``scipy.sparse.linalg.splu``) and multi-right-hand-side solves
  for the requested columns, in chunks of bounded memory; ``O(#columns x nnz(LU))`` time.
* ``"dense"``: ``numpy.linalg.inv`` (small matrices).

``"auto"`` takes ``"dense"`` up to ``dense_limit`` rows, otherwise ``"levels"`` unless its
blocks would need more than ``memory_limit`` bytes, then ``"columns"``.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import connected_components, dijkstra

logger = logging.getLogger(__name__)

__all__ = ["METHODS", "bfs_levels", "inverse_entries", "levels_memory"]

METHODS = ("auto", "levels", "columns", "dense")


def bfs_levels(graph: sp.spmatrix) -> np.ndarray:
    """Breadth-first level (S,) of every node of an undirected sparse graph, components one after
    the other: each component is levelled from a pseudo-peripheral node (two BFS sweeps) and its
    levels are offset past the previous component's, so edges join equal or adjacent levels."""
    n = graph.shape[0]
    ncomp, labels = connected_components(graph, directed=False)
    first = np.full(ncomp, n, dtype=np.int64)
    np.minimum.at(first, labels, np.arange(n))
    dist = dijkstra(graph, directed=False, indices=first, unweighted=True, min_only=True)
    far = np.zeros(ncomp, dtype=np.int64)  # the farthest node of each component from `first`
    order = np.lexsort((np.arange(n), -dist, labels))
    starts = np.searchsorted(labels[order], np.arange(ncomp))
    far[:] = order[starts]
    dist = dijkstra(graph, directed=False, indices=far, unweighted=True, min_only=True)
    level = dist.astype(np.int64)
    depth = np.zeros(ncomp, dtype=np.int64)
    np.maximum.at(depth, labels, level)
    offset = np.concatenate([[0], np.cumsum(depth + 1)[:-1]])
    return level + offset[labels]


def _blocks(
    A: sp.coo_matrix, level: np.ndarray, local: np.ndarray, width: np.ndarray
) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """Dense diagonal, upper and lower blocks of the level-ordered ``A`` (lists of arrays)."""
    L = len(width)
    lr, lc = level[A.row], level[A.col]
    if np.any(np.abs(lr - lc) > 1):  # pragma: no cover - guaranteed by bfs_levels
        raise RuntimeError("inverse_entries: the level ordering is not block tridiagonal")
    out = []
    for shift, rows_w, cols_w in (
        (0, width, width),
        (1, width[:-1], width[1:]),
        (-1, width[1:], width[:-1]),
    ):
        size = rows_w * cols_w
        off = np.concatenate([[0], np.cumsum(size)])
        keep = (lc - lr) == shift
        blk = lr[keep] if shift >= 0 else lc[keep]
        flat = np.bincount(
            off[blk] + local[A.row[keep]] * cols_w[blk] + local[A.col[keep]],
            weights=A.data[keep],
            minlength=int(off[-1]),
        )
        out.append(
            [flat[off[i] : off[i + 1]].reshape(rows_w[i], cols_w[i]) for i in range(len(size))]
        )
    diag, upper, lower = out
    assert len(diag) == L
    return diag, upper, lower


def _levels(A: sp.csr_matrix, rows: np.ndarray, cols: np.ndarray, level: np.ndarray) -> np.ndarray:
    n = A.shape[0]
    L = int(level.max()) + 1 if n else 0
    order = np.argsort(level, kind="stable")
    width = np.bincount(level, minlength=L)
    start = np.concatenate([[0], np.cumsum(width)])
    local = np.empty(n, dtype=np.int64)
    local[order] = np.arange(n) - start[level[order]]
    diag, upper, lower = _blocks(A.tocoo(), level, local, width)
    # requested entries grouped by (column level, row level - column level)
    cl, dl = level[cols], level[rows] - level[cols]
    key = cl * 3 + (dl + 1)
    req = np.argsort(key, kind="stable")
    bounds = np.searchsorted(key[req], np.arange(3 * L + 1))
    out = np.empty(len(rows))

    def take(col_level: int, shift: int, block: np.ndarray) -> None:
        k = col_level * 3 + shift + 1
        idx = req[bounds[k] : bounds[k + 1]]
        if len(idx):
            out[idx] = block[local[rows[idx]], local[cols[idx]]]

    g: list[Any] = [np.linalg.inv(diag[0])]  # arrays, set to None once passed (below)
    for i in range(1, L):
        g.append(np.linalg.inv(diag[i] - lower[i - 1] @ g[i - 1] @ upper[i - 1]))
    G = g[L - 1]
    take(L - 1, 0, G)
    for i in range(L - 2, -1, -1):
        X = g[i] @ upper[i]  # g_i A_{i,i+1}
        G_up = -X @ G  # G_{i,i+1}
        G_low = -G @ (lower[i] @ g[i])  # G_{i+1,i}
        G = g[i] - X @ G_low  # G_{i,i}
        take(i + 1, -1, G_up)
        take(i, 1, G_low)
        take(i, 0, G)
        g[i + 1] = None  # free as we go
    return out


def _columns(
    A: sp.csc_matrix, rows: np.ndarray, cols: np.ndarray, memory_limit: float
) -> np.ndarray:
    n = A.shape[0]
    lu = spla.splu(A.tocsc())
    out = np.empty(len(rows))
    ucols, inv = np.unique(cols, return_inverse=True)
    chunk = max(1, int(memory_limit // (8 * max(n, 1))))
    order = np.argsort(inv, kind="stable")
    bounds = np.searchsorted(inv[order], np.arange(len(ucols) + 1))
    for lo in range(0, len(ucols), chunk):
        hi = min(lo + chunk, len(ucols))
        rhs = np.zeros((n, hi - lo))
        rhs[ucols[lo:hi], np.arange(hi - lo)] = 1.0
        X = lu.solve(rhs)
        idx = order[bounds[lo] : bounds[hi]]
        out[idx] = X[rows[idx], inv[idx] - lo]
    return out


def levels_memory(width: np.ndarray, nnz: int, entries: int) -> float:
    """Peak bytes of the ``"levels"`` method for level widths ``width``: the diagonal and the two
    off-diagonal block lists (``<= 3 sum w^2``), the forward inverses ``g_l`` (``sum w^2``) and
    the backward blocks (measured: ~4.3 words per ``w^2`` in all, so 5 are counted), four blocks
    of the widest level in flight, and ~10 words per non-zero / requested entry (the symmetrised
    pattern, the level-ordered copy, the index arrays).

    An upper bound on tracemalloc's peak on grid MDPs (tested: 1.3-1.5x of the measured peak for
    1,600-40,000 states, the margin shrinking towards 5 / 4.3 with size; the previous
    ``16 sum w^2`` under-counted 2.1-2.7x).
    """
    w = np.asarray(width, dtype=np.float64)
    wmax = float(w.max()) if len(w) else 0.0
    return 8.0 * (5.0 * float((w**2).sum()) + 4.0 * wmax**2 + 10.0 * (nnz + entries))


def inverse_entries(
    A: sp.spmatrix | np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    *,
    method: str = "auto",
    dense_limit: int = 1500,
    memory_limit: float = 2e9,
) -> np.ndarray:
    """Exact entries ``(A^-1)[rows[k], cols[k]]`` (K,) of a non-singular square ``A``.

    Args:
        A: (n, n) scipy sparse matrix (or dense array).
        rows, cols: (K,) integer indices of the wanted entries.
        method: ``"auto"``, ``"levels"``, ``"columns"`` or ``"dense"`` (module docstring).
        dense_limit: ``"auto"`` inverts densely up to this many rows.
        memory_limit: bytes ``"auto"`` allows the level blocks, and the chunk size of
            ``"columns"``.

    Returns:
        (K,) float64.

    Raises:
        ValueError: for a non-square ``A``, indices out of range or an unknown method.
    """
    if method not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"A: expected a square matrix, got shape {A.shape}")
    n = A.shape[0]
    rows = np.asarray(rows, dtype=np.int64).ravel()
    cols = np.asarray(cols, dtype=np.int64).ravel()
    if rows.shape != cols.shape:
        raise ValueError(f"rows/cols: expected equal shapes, got {rows.shape} and {cols.shape}")
    if len(rows) and (min(rows.min(), cols.min()) < 0 or max(rows.max(), cols.max()) >= n):
        raise ValueError(f"rows/cols: indices must lie in [0, {n})")
    if len(rows) == 0:
        return np.zeros(0)
    if method == "auto":
        method = "dense" if n <= dense_limit else "levels"
    if method == "dense":
        dense = (
            A.toarray()  # type: ignore[union-attr]  # scipy: sp.issparse does not narrow
            if sp.issparse(A)
            else np.asarray(A, dtype=np.float64)
        )
        return np.linalg.inv(dense)[rows, cols]
    A = sp.csr_matrix(A, dtype=np.float64)
    if method == "levels":
        pattern = (abs(A) + abs(A.T)).tocsr()
        pattern = pattern + sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
        pattern = (pattern + pattern.T).tocsr()
        level = bfs_levels(pattern)
        width = np.bincount(level)
        need = levels_memory(width, pattern.nnz, len(rows))
        if need <= memory_limit:
            logger.debug(
                "inverse_entries: %d levels, widest %d, %.3g GB",
                len(width),
                width.max(),
                need / 1e9,
            )
            return _levels(A, rows, cols, level)
        logger.warning(
            "inverse_entries: the level blocks of this %d x %d system need ~%.3g GB > "
            "memory_limit %.3g GB; solving %d columns with one sparse LU instead (exact, but "
            "O(#columns x nnz(LU)) time: hours for 10^6 states). With the memory available, "
            "method='levels' (PolicyNeighbourhood(sparse_inverse='levels')) keeps the blocks",
            n,
            n,
            need / 1e9,
            memory_limit / 1e9,
            len(np.unique(cols)),
        )
    return _columns(A, rows, cols, memory_limit / 4)
