"""Structure graphs against direct constructions (all pairs, hand-listed edges)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from salnet.model.graphs import angular_knn_edges, edges_to_graph, grid_edges, knn_edges


def test_grid_edges_are_exactly_the_manhattan_distance_one_pairs():
    H, W = 3, 4
    expected = {
        (i, j)
        for i, j in itertools.combinations(range(H * W), 2)
        if abs(i // W - j // W) + abs(i % W - j % W) == 1
    }
    e = grid_edges(H, W)
    assert set(map(tuple, e.tolist())) == expected and len(e) == len(expected)
    assert np.all(e[:, 0] < e[:, 1])
    with pytest.raises(ValueError, match="positive"):
        grid_edges(0, 3)


def test_knn_edges_match_brute_force(rng):
    pts = rng.normal(size=(30, 3))
    k = 4
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    expected = set()
    for i in range(len(pts)):
        for j in np.argsort(d[i])[:k]:
            expected.add((min(i, j), max(i, j)))
    assert set(map(tuple, knn_edges(pts, k).tolist())) == expected
    for bad, match in [(pts[:1], "N >= 2"), (np.full((3, 2), np.nan), "NaN"), (pts, "k")]:
        with pytest.raises(ValueError, match=match):
            knn_edges(bad, 0 if match == "k" else 1)


def test_angular_knn_uses_angles_not_lengths():
    # four directions at 0, 10, 90 and 180 degrees, with very different lengths
    ang = np.deg2rad([0, 10, 90, 180])
    dirs = np.stack([np.cos(ang), np.sin(ang)], 1) * np.array([[1], [50], [0.1], [3]])
    e = set(map(tuple, angular_knn_edges(dirs, 1).tolist()))
    assert e == {(0, 1), (1, 2), (2, 3)}  # each direction's angular nearest neighbour
    with pytest.raises(ValueError, match="non-zero"):
        angular_knn_edges(np.zeros((3, 2)), 1)


def test_edges_to_graph_round_trip():
    g = edges_to_graph(5, grid_edges(1, 5))
    assert g.number_of_nodes() == 5 and g.number_of_edges() == 4
