"""Structure graphs over states (paper section 3.2): which pairs of states should share actions.

Every builder returns an integer array ``edges`` of shape (E, 2) with ``edges[:, 0] <
edges[:, 1]``, each undirected edge once, sorted lexicographically: the layout
:class:`salnet.StructuredMDP` takes.

* :func:`grid_edges`: the 4-neighbour (Manhattan distance 1) grid of the gridworld (section 4.1);
* :func:`knn_edges`: the symmetrised k-nearest-neighbour graph under the Euclidean distance
  (section 4.2, ``k = 6`` over surface points), built with ``scipy.spatial.cKDTree``;
* :func:`angular_knn_edges`: kNN over unit directions under the angular distance
  ``arccos(u . v)`` (section 4.2, ``k = 2`` over hand orientations).
"""

from __future__ import annotations

import networkx as nx
import numpy as np
from scipy.spatial import cKDTree

__all__ = ["angular_knn_edges", "edges_to_graph", "grid_edges", "knn_edges"]


def _canonical(pairs: np.ndarray) -> np.ndarray:
    if len(pairs) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    e = np.sort(np.asarray(pairs, dtype=np.int64), axis=1)
    e = e[e[:, 0] != e[:, 1]]
    return np.unique(e, axis=0)


def grid_edges(height: int, width: int) -> np.ndarray:
    """4-neighbour edges of a ``height x width`` grid, states numbered row-major ``r * width + c``.

    Returns:
        (E, 2) with ``E = height (width - 1) + width (height - 1)``.
    """
    if height < 1 or width < 1:
        raise ValueError(f"grid_edges: expected positive height and width, got {height} x {width}")
    idx = np.arange(height * width).reshape(height, width)
    horiz = np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], 1)
    vert = np.stack([idx[:-1, :].ravel(), idx[1:, :].ravel()], 1)
    return _canonical(np.concatenate([horiz, vert]))


def knn_edges(points: np.ndarray, k: int) -> np.ndarray:
    """Symmetrised kNN graph: ``(i, j)`` is an edge if j is among i's k nearest or vice versa.

    Args:
        points: (N, D) coordinates.
        k: neighbours per point, ``1 <= k < N``.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or len(pts) < 2:
        raise ValueError(f"knn_edges: expected points of shape (N >= 2, D), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("knn_edges: points contain NaN or inf")
    if not 1 <= k < len(pts):
        raise ValueError(f"knn_edges: expected 1 <= k < N = {len(pts)}, got k = {k}")
    _, nn = cKDTree(pts).query(pts, k=k + 1)
    src = np.repeat(np.arange(len(pts)), k)
    # drop each point itself (first column, unless duplicates reorder it: drop i == j anywhere)
    pairs = np.stack([src, nn[:, 1:].ravel()], 1)
    return _canonical(pairs)


def angular_knn_edges(directions: np.ndarray, k: int) -> np.ndarray:
    """kNN graph over unit vectors under the angular distance ``arccos(u . v)``.

    The angular distance is monotone in the chordal distance ``||u - v||`` of unit vectors, so the
    Euclidean kNN of the normalised directions is the angular kNN.

    Args:
        directions: (N, D) non-zero direction vectors (normalised here).
    """
    d = np.asarray(directions, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"angular_knn_edges: expected directions (N, D), got {d.shape}")
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    if np.any(norm == 0) or not np.all(np.isfinite(norm)):
        raise ValueError("angular_knn_edges: directions must be finite and non-zero")
    return knn_edges(d / norm, k)


def edges_to_graph(num_nodes: int, edges: np.ndarray) -> nx.Graph:
    """The networkx graph of an (E, 2) edge array over nodes ``0..num_nodes-1``."""
    g = nx.Graph()
    g.add_nodes_from(range(num_nodes))
    g.add_edges_from(map(tuple, np.asarray(edges, dtype=np.int64)))
    return g
