"""The ``"levels"`` memory estimate of :mod:`salnet.model.selected_inverse` against the measured
peak (tracemalloc sees numpy's buffers), and the fallback to column solves saying so."""

from __future__ import annotations

import logging
import tracemalloc

import numpy as np
import pytest
import scipy.sparse as sp

from salnet.model.selected_inverse import bfs_levels, inverse_entries, levels_memory


def _grid_system(n: int) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray]:
    """``I - 0.2 (grid adjacency)`` on an n x n grid (diagonally dominant, like I - gamma P) and
    the diagonal plus every edge as requested entries."""
    S = n * n
    idx = np.arange(S).reshape(n, n)
    r = np.concatenate([idx[:, :-1].ravel(), idx[:-1, :].ravel()])
    c = np.concatenate([idx[:, 1:].ravel(), idx[1:, :].ravel()])
    off = sp.coo_matrix((np.full(len(r), -0.2), (r, c)), shape=(S, S))
    A = (off + off.T + sp.identity(S)).tocsr()
    return A, np.concatenate([np.arange(S), r]), np.concatenate([np.arange(S), c])


@pytest.mark.parametrize("n", [40, 100])
def test_levels_memory_bounds_the_measured_peak(n):
    A, rows, cols = _grid_system(n)
    pattern = (abs(A) + abs(A.T)).tocsr()
    width = np.bincount(bfs_levels(pattern))
    need = levels_memory(width, pattern.nnz, len(rows))
    tracemalloc.start()
    try:
        got = inverse_entries(A, rows, cols, method="levels")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak <= need <= 2.0 * peak, (peak, need)
    if n <= 40:  # and the entries are exact (dense inverse as ground truth)
        dense = np.linalg.inv(A.toarray())
        np.testing.assert_allclose(got, dense[rows, cols], rtol=1e-10, atol=1e-12)


def test_auto_falls_back_to_columns_with_a_warning(caplog):
    A, rows, cols = _grid_system(20)
    with caplog.at_level(logging.WARNING, logger="salnet.model.selected_inverse"):
        got = inverse_entries(A, rows, cols, method="auto", dense_limit=0, memory_limit=1e5)
    assert "memory_limit" in caplog.text and "columns" in caplog.text
    np.testing.assert_allclose(got, np.linalg.inv(A.toarray())[rows, cols], rtol=1e-10)
