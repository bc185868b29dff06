"""Tests for salnet.planning.mrf against independent ground truth.

Ground truths used: enumeration of all 2^n binary labellings (min-cut backends),
of all keep/switch choices of a move (expansion optimality), of all labellings
(``exact_map``, itself checked against ``itertools.product``), PyMaxflow's own
``fastmin.aexpansion_grid``, and a 3x3 grid solved by hand.
"""

from __future__ import annotations

import itertools
import logging
import math

import maxflow.fastmin
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from salnet.model.graphs import grid_edges
from salnet.planning import mrf
from salnet.planning.mrf import (
    alpha_expansion,
    exact_map,
    expansion_move,
    icm,
    potts_energy,
    scipy_cut_error_bound,
    solve_binary_pymaxflow,
    solve_binary_scipy,
)

BACKENDS = ["pymaxflow", "scipy"]
SOLVERS = {"pymaxflow": solve_binary_pymaxflow, "scipy": solve_binary_scipy}
HYP = settings(max_examples=60, deadline=None)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20120601)


# --------------------------------------------------------------------------- #
# Problem generators and brute-force references                               #
# --------------------------------------------------------------------------- #
@st.composite
def potts_problems(draw, max_nodes=7, min_labels=1, max_labels=4, forbid=True):
    """Random (scores, edges, weights) on a random general graph, -inf masks included."""
    n = draw(st.integers(1, max_nodes))
    n_labels = draw(st.integers(min_labels, max_labels))
    scores = draw(arrays(np.float64, (n, n_labels), elements=st.floats(-4, 4, allow_nan=False)))
    if forbid:
        mask = draw(arrays(np.bool_, (n, n_labels)))
        keep = draw(arrays(np.int64, (n,), elements=st.integers(0, n_labels - 1)))
        mask[np.arange(n), keep] = False
        scores[mask] = -np.inf
    pairs = list(itertools.combinations(range(n), 2))
    chosen = draw(st.lists(st.sampled_from(pairs), unique=True)) if pairs else []
    edges = np.array(chosen, dtype=np.int64).reshape(-1, 2)
    weights = draw(arrays(np.float64, (len(edges),), elements=st.floats(0, 4)))
    return scores, edges, weights


def random_problem(rng, n, n_labels, *, k=3, forbid=0.2, w_scale=1.0):
    """A kNN graph on random 2-D points with random scores, weights and -inf masks."""
    points = rng.uniform(size=(n, 2))
    dist = np.linalg.norm(points[:, None] - points[None], axis=-1)
    np.fill_diagonal(dist, np.inf)
    nearest = np.argsort(dist, axis=1)[:, :k]
    pairs = {(min(i, j), max(i, j)) for i in range(n) for j in nearest[i]}
    edges = np.array(sorted(pairs), dtype=np.int64)
    scores = rng.normal(size=(n, n_labels))
    mask = rng.uniform(size=scores.shape) < forbid
    mask[np.arange(n), rng.integers(n_labels, size=n)] = False
    scores[mask] = -np.inf
    weights = rng.uniform(0, w_scale, size=len(edges))
    return scores, edges, weights


def magnitude(scores, weights):
    finite = np.where(np.isfinite(scores), np.abs(scores), 0.0)
    return float(finite.max(axis=1).sum() + weights.sum()) + 1.0


def binary_energy(cost0, cost1, pi, pj, pw, x):
    x = np.asarray(x, dtype=bool)
    return float(np.where(x, cost1, cost0).sum() + pw[x[pi] != x[pj]].sum())


def best_binary_bruteforce(cost0, cost1, pi, pj, pw):
    return min(
        binary_energy(cost0, cost1, pi, pj, pw, x)
        for x in itertools.product([False, True], repeat=len(cost0))
    )


def expansion_candidates(scores, labels, alpha):
    """Every labelling one alpha-expansion away from labels (alpha-allowed nodes only)."""
    free = np.flatnonzero(np.isfinite(scores[:, alpha]) & (labels != alpha))
    for choice in itertools.product([False, True], repeat=len(free)):
        z = labels.copy()
        z[free[np.array(choice, dtype=bool)]] = alpha
        yield z


def best_expansion_bruteforce(scores, edges, weights, labels, alpha):
    return max(
        potts_energy(scores, edges, weights, z) for z in expansion_candidates(scores, labels, alpha)
    )


def exact_optimum_itertools(scores, edges, weights):
    """Independent enumeration with itertools, over all L^S labellings."""
    n, n_labels = scores.shape
    return max(
        potts_energy(scores, edges, weights, np.array(y))
        for y in itertools.product(range(n_labels), repeat=n)
    )


def potts_costs(scores, edges, weights, labels):
    """BVZ's non-negative form: D(y) with D_s(l) = max_l' s[s, l'] - s[s, l], V(y)."""
    data = (scores.max(axis=1) - scores[np.arange(len(labels)), labels]).sum()
    smooth = weights[labels[edges[:, 0]] != labels[edges[:, 1]]].sum()
    return float(data), float(smooth)


def argmax_init(scores):
    return np.argmax(scores, axis=1).astype(np.int64)


# --------------------------------------------------------------------------- #
# potts_energy                                                                #
# --------------------------------------------------------------------------- #
def test_potts_energy_by_hand():
    scores = np.array([[1.0, 2.0], [0.5, -np.inf], [3.0, 0.0]])
    edges = np.array([[0, 1], [1, 2], [0, 2]])
    weights = np.array([10.0, 20.0, 40.0])
    # y = (0, 0, 0): 1 + 0.5 + 3 + 10 + 20 + 40
    assert potts_energy(scores, edges, weights, np.array([0, 0, 0])) == pytest.approx(74.5)
    # y = (1, 0, 1): 2 + 0.5 + 0 + [only (0, 2) agrees] 40
    assert potts_energy(scores, edges, weights, np.array([1, 0, 1])) == pytest.approx(42.5)
    assert potts_energy(scores, edges, weights, np.array([0, 1, 0])) == -np.inf


def test_potts_energy_accepts_torch():
    torch = pytest.importorskip("torch")
    scores = torch.tensor([[1.0, 2.0], [0.5, 0.0]], dtype=torch.float32)
    edges = torch.tensor([[0, 1]])
    weights = torch.tensor([3.0])
    assert potts_energy(scores, edges, weights, torch.tensor([1, 1])) == pytest.approx(5.0)
    y = alpha_expansion(scores, edges, weights)
    assert y.dtype == np.int64 and y.tolist() == [1, 1]


def test_grid_edges():
    e = grid_edges(2, 3)
    assert sorted(map(tuple, e.tolist())) == [
        (0, 1),
        (0, 3),
        (1, 2),
        (1, 4),
        (2, 5),
        (3, 4),
        (4, 5),
    ]


# --------------------------------------------------------------------------- #
# Min-cut backends                                                            #
# --------------------------------------------------------------------------- #
@st.composite
def binary_problems(draw, max_nodes=8):
    n = draw(st.integers(1, max_nodes))
    cost0 = draw(arrays(np.float64, (n,), elements=st.floats(-5, 5)))
    cost1 = draw(arrays(np.float64, (n,), elements=st.floats(-5, 5)))
    pairs = list(itertools.combinations(range(n), 2))
    chosen = draw(st.lists(st.sampled_from(pairs), unique=True)) if pairs else []
    pi = np.array([p[0] for p in chosen], dtype=np.int64)
    pj = np.array([p[1] for p in chosen], dtype=np.int64)
    pw = draw(arrays(np.float64, (len(chosen),), elements=st.floats(0, 5)))
    return cost0, cost1, pi, pj, pw


@pytest.mark.parametrize("backend", BACKENDS)
@HYP
@given(problem=binary_problems())
def test_binary_solver_is_optimal(backend, problem):
    x = SOLVERS[backend](*problem)
    assert x.shape == (len(problem[0]),) and x.dtype == bool
    tol = 1e-9 if backend == "pymaxflow" else scipy_cut_error_bound(*problem) + 1e-12
    assert binary_energy(*problem, x) <= best_binary_bruteforce(*problem) + tol


def test_scipy_bound_is_small_and_tight_capacities_are_solved(rng):
    # A 1e-7 difference survives the 2**30 quantisation of a tiny problem.
    cost0 = np.array([1.0, 0.0])
    cost1 = np.array([0.0, 1.0 - 1e-7])
    pi, pj, pw = np.array([0]), np.array([1]), np.array([2.0])
    assert scipy_cut_error_bound(cost0, cost1, pi, pj, pw) < 2e-8  # (2 + 1) * 4 / 2**30
    # both switch: 0 + (1 - 1e-7) beats both keep (1 + 0) and any split (>= 2)
    assert solve_binary_scipy(cost0, cost1, pi, pj, pw).tolist() == [True, True]


# --------------------------------------------------------------------------- #
# Expansion move                                                              #
# --------------------------------------------------------------------------- #
@HYP
@given(problem=potts_problems(max_nodes=6), data=st.data())
def test_expansion_construction_matches_potts_energy(problem, data):
    """B(x) - B(0) of the built binary problem equals -(F(z(x)) - F(y)) for every x."""
    scores, edges, weights = problem
    n_labels = scores.shape[1]
    labels = np.array(
        [data.draw(st.sampled_from(np.flatnonzero(np.isfinite(r)).tolist())) for r in scores]
    )
    alpha = data.draw(st.integers(0, n_labels - 1))
    active, cost0, cost1, pi, pj, pw = mrf._expansion_binary_problem(
        scores, edges, weights, labels, alpha
    )
    assert (pw >= 0).all()
    assert set(active.tolist()) == set(
        np.flatnonzero(np.isfinite(scores[:, alpha]) & (labels != alpha)).tolist()
    )
    base_b = binary_energy(cost0, cost1, pi, pj, pw, np.zeros(len(active), dtype=bool))
    base_f = potts_energy(scores, edges, weights, labels)
    for x in itertools.product([False, True], repeat=len(active)):
        x = np.array(x, dtype=bool)
        z = labels.copy()
        z[active[x]] = alpha
        delta_b = binary_energy(cost0, cost1, pi, pj, pw, x) - base_b
        delta_f = potts_energy(scores, edges, weights, z) - base_f
        assert delta_b == pytest.approx(-delta_f, abs=1e-9)


def test_expansion_move_needs_pairwise_term_between_two_other_labels():
    # Nodes 0 (label 1) and 1 (label 2), alpha = 0, w = 3. Scores to maximise:
    #   keep both: 1 + 1 = 2; switch one: 1 + 0 (no agreement) = 1; switch both:
    #   0 + 0 + 3 = 3.  Only the joint switch pays -> a correct y_i != y_j edge.
    scores = np.array([[0.0, 1.0, -np.inf], [0.0, -np.inf, 1.0]])
    edges, weights = np.array([[0, 1]]), np.array([3.0])
    for backend in BACKENDS:
        assert expansion_move(scores, edges, weights, np.array([1, 2]), 0, backend).tolist() == [
            0,
            0,
        ]
    # With w = 0.5 the joint switch (0.5) loses to keeping both (2).
    for backend in BACKENDS:
        got = expansion_move(scores, edges, np.array([0.5]), np.array([1, 2]), 0, backend)
        assert got.tolist() == [1, 2]


@pytest.mark.parametrize("backend", BACKENDS)
@HYP
@given(problem=potts_problems(max_nodes=8), data=st.data())
def test_expansion_move_is_optimal_among_binary_moves(backend, problem, data):
    scores, edges, weights = problem
    labels = np.array(
        [data.draw(st.sampled_from(np.flatnonzero(np.isfinite(r)).tolist())) for r in scores]
    )
    alpha = data.draw(st.integers(0, scores.shape[1] - 1))
    moved = expansion_move(scores, edges, weights, labels, alpha, backend)
    # it is an expansion of labels
    assert np.all((moved == labels) | (moved == alpha))
    assert np.all(np.isfinite(scores[np.arange(len(moved)), moved]))
    got = potts_energy(scores, edges, weights, moved)
    best = best_expansion_bruteforce(scores, edges, weights, labels, alpha)
    assert got >= best - 1e-9 - 4e-9 * magnitude(scores, weights)
    assert got >= potts_energy(scores, edges, weights, labels) - 1e-9  # moves never hurt


@HYP
@given(problem=potts_problems(max_nodes=8), data=st.data())
def test_backends_agree_on_each_move(problem, data):
    scores, edges, weights = problem
    labels = np.array(
        [data.draw(st.sampled_from(np.flatnonzero(np.isfinite(r)).tolist())) for r in scores]
    )
    alpha = data.draw(st.integers(0, scores.shape[1] - 1))
    binary = mrf._expansion_binary_problem(scores, edges, weights, labels, alpha)[1:]
    bound = scipy_cut_error_bound(*binary) if len(binary[0]) else 0.0
    e_pm = potts_energy(
        scores, edges, weights, expansion_move(scores, edges, weights, labels, alpha, "pymaxflow")
    )
    e_sc = potts_energy(
        scores, edges, weights, expansion_move(scores, edges, weights, labels, alpha, "scipy")
    )
    assert abs(e_pm - e_sc) <= bound + 1e-9


# --------------------------------------------------------------------------- #
# alpha_expansion                                                             #
# --------------------------------------------------------------------------- #
def test_hand_built_3x3_grid():
    # Nodes row-major 0..8, 4-neighbour grid, w = 1 on all 12 edges, labels {0, 1, 2}.
    #   left column (0, 3, 6): scores (0, 10, 0)    right column (2, 5, 8): (0, 0, 10)
    #   middle nodes 1, 7: (1.1, 0.2, 0.1)          middle node 4: (1.1, 0.2, 0.6)
    # Outer columns: the claimed optimum scores 60 (outer unaries) + 4 (outer vertical
    # edges) + 5.8 (middle, below) = 69.8, while any labelling with an outer node off
    # its preferred label scores at most 50 + 3.3 + 12 < 69.8. So outer = 1 | 2.
    # Middle column m = (m1, m4, m7): each middle node earns its unary plus 1 from the
    # horizontal edge to the outer neighbour sharing its label (0 for label 0), plus
    # the two vertical middle edges. Per-node terms (label 0/1/2):
    #   nodes 1, 7: 1.1 / 1.2 / 1.1        node 4: 1.1 / 1.2 / 1.6
    # All equal: l=0 -> 3.3 + 2 = 5.3, l=1 -> 3.6 + 2 = 5.6, l=2 -> 3.8 + 2 = 5.8;
    # one vertical agreement -> <= 4.0 + 1 = 5.0; none -> <= 4.0. Optimum: m = (2, 2, 2),
    # energy 69.8. The argmax init has m = (0, 0, 0) (5.3), a fixed point of ICM
    # (node 4: 1.1 + 2 vertical > 1.6); expansion goes 0 -> alpha=1 (5.6) -> alpha=2 (5.8).
    outer_left, outer_right = [0.0, 10.0, 0.0], [0.0, 0.0, 10.0]
    mid, centre = [1.1, 0.2, 0.1], [1.1, 0.2, 0.6]
    scores = np.array(
        [
            outer_left,
            mid,
            outer_right,
            outer_left,
            centre,
            outer_right,
            outer_left,
            mid,
            outer_right,
        ]
    )
    edges = grid_edges(3, 3)
    weights = np.ones(len(edges))
    expected = np.array([[1, 2, 2], [1, 2, 2], [1, 2, 2]]).ravel()
    for backend in BACKENDS:
        y = alpha_expansion(scores, edges, weights, backend=backend)
        np.testing.assert_array_equal(y, expected)
    assert potts_energy(scores, edges, weights, expected) == pytest.approx(69.8)
    np.testing.assert_array_equal(exact_map(scores, edges, weights), expected)
    icm_y = icm(scores, edges, weights)
    np.testing.assert_array_equal(icm_y.reshape(3, 3)[:, 1], [0, 0, 0])
    # after one alpha=1 move from the argmax init the middle column is all 1
    after_one = expansion_move(scores, edges, weights, argmax_init(scores), 1)
    np.testing.assert_array_equal(after_one.reshape(3, 3)[:, 1], [1, 1, 1])


@pytest.mark.parametrize("backend", BACKENDS)
@HYP
@given(problem=potts_problems(max_nodes=7))
def test_within_factor_two_of_exact_optimum(backend, problem):
    scores, edges, weights = problem
    y = alpha_expansion(scores, edges, weights, backend=backend)
    y_star = exact_map(scores, edges, weights)
    tol = 1e-9 + 4e-9 * magnitude(scores, weights)
    # BVZ Theorem 6.1 in its strong form: D(y) + V(y) <= D(y*) + 2 V(y*)
    data, smooth = potts_costs(scores, edges, weights, y)
    data_star, smooth_star = potts_costs(scores, edges, weights, y_star)
    assert data + smooth <= data_star + 2 * smooth_star + tol
    assert (
        potts_energy(scores, edges, weights, y)
        <= potts_energy(scores, edges, weights, y_star) + tol
    )


@pytest.mark.parametrize("backend", BACKENDS)
@HYP
@given(problem=potts_problems(max_nodes=8, min_labels=2, max_labels=2))
def test_two_labels_is_exact(backend, problem):
    scores, edges, weights = problem
    y = alpha_expansion(scores, edges, weights, backend=backend)
    best = potts_energy(scores, edges, weights, exact_map(scores, edges, weights))
    assert potts_energy(scores, edges, weights, y) >= best - 1e-9 - 4e-9 * magnitude(
        scores, weights
    )


@pytest.mark.parametrize("backend", BACKENDS)
@HYP
@given(problem=potts_problems(max_nodes=6), data=st.data())
def test_converged_labelling_admits_no_improving_expansion(backend, problem, data):
    scores, edges, weights = problem
    init = np.array(
        [data.draw(st.sampled_from(np.flatnonzero(np.isfinite(r)).tolist())) for r in scores]
    )
    y = alpha_expansion(scores, edges, weights, init=init, backend=backend)
    value = potts_energy(scores, edges, weights, y)
    assert value >= potts_energy(scores, edges, weights, init) - 1e-9
    tol = 1e-9 + 4e-9 * magnitude(scores, weights)
    for alpha in range(scores.shape[1]):
        assert best_expansion_bruteforce(scores, edges, weights, y, alpha) <= value + tol


@pytest.mark.parametrize("backend", BACKENDS)
def test_energy_is_monotone_over_cycles(backend, rng):
    for _ in range(5):
        scores, edges, weights = random_problem(rng, 40, 5, w_scale=2.0)
        init = np.array([rng.choice(np.flatnonzero(np.isfinite(r))) for r in scores])
        values = [potts_energy(scores, edges, weights, init)]
        for cycles in range(1, 6):
            y = alpha_expansion(
                scores, edges, weights, init=init, backend=backend, max_cycles=cycles
            )
            values.append(potts_energy(scores, edges, weights, y))
        assert np.all(np.diff(values) >= -1e-12), values
        assert values[-1] > values[0]  # a random init is never a local optimum here


def test_backends_agree_on_random_graphs(rng):
    for n, n_labels in [(30, 3), (60, 5), (120, 4)]:
        scores, edges, weights = random_problem(rng, n, n_labels, k=4)
        e_pm = potts_energy(
            scores, edges, weights, alpha_expansion(scores, edges, weights, backend="pymaxflow")
        )
        e_sc = potts_energy(
            scores, edges, weights, alpha_expansion(scores, edges, weights, backend="scipy")
        )
        # per-move bound of solve_binary_scipy, (n + m) * C / 2**30 with C <= 2 magnitude,
        # for one cycle of moves
        bound = n_labels * (n + len(edges)) * 2 * magnitude(scores, weights) / 2.0**30
        assert abs(e_pm - e_sc) <= bound


@pytest.mark.parametrize("backend", BACKENDS)
def test_zero_weights_give_argmax(backend, rng):
    scores, edges, _ = random_problem(rng, 50, 4)
    scores[3] = [1.0, 1.0, -np.inf, 0.0]  # a tie: argmax takes the first
    y = alpha_expansion(scores, edges, np.zeros(len(edges)), backend=backend)
    np.testing.assert_array_equal(y, np.argmax(scores, axis=1))
    np.testing.assert_array_equal(
        icm(scores, edges, np.zeros(len(edges))), np.argmax(scores, axis=1)
    )


@pytest.mark.parametrize(
    "shape,n_labels,w", [((6, 7), 3, 0.7), ((12, 12), 4, 1.0), ((9, 15), 5, 0.4)]
)
def test_no_worse_than_pymaxflow_fastmin(shape, n_labels, w, rng):
    height, width = shape
    edges = grid_edges(height, width)
    weights = np.full(len(edges), w)
    for _ in range(3):
        scores = rng.normal(size=(height * width, n_labels))
        # fastmin minimises sum D + sum V; ours maximises scores + w [equal]:
        # D = -scores, V = w (1 - I) differ from ours by the constant w E.
        theirs = (
            maxflow.fastmin.aexpansion_grid(
                -scores.reshape(height, width, n_labels), w * (1 - np.eye(n_labels))
            )
            .ravel()
            .astype(np.int64)
        )
        for backend in BACKENDS:
            ours = alpha_expansion(scores, edges, weights, backend=backend)
            assert (
                potts_energy(scores, edges, weights, ours)
                >= potts_energy(scores, edges, weights, theirs) - 1e-6
            )


@pytest.mark.parametrize("backend", BACKENDS)
@HYP
@given(problem=potts_problems(max_nodes=8))
def test_forbidden_labels_never_chosen(backend, problem):
    scores, edges, weights = problem
    rows = np.arange(len(scores))
    for y in (
        alpha_expansion(scores, edges, weights, backend=backend),
        icm(scores, edges, weights),
        exact_map(scores, edges, weights),
    ):
        assert np.all(np.isfinite(scores[rows, y]))


@pytest.mark.parametrize("backend", BACKENDS)
def test_forbidden_label_resists_strong_neighbours(backend):
    # A star: the centre forbids label 1, its 5 leaves strongly want 1 and pull hard.
    scores = np.array([[0.0, -np.inf]] + [[0.0, 5.0]] * 5)
    edges = np.array([[0, k] for k in range(1, 6)])
    weights = np.full(5, 1e6)
    y = alpha_expansion(scores, edges, weights, init=np.zeros(6, dtype=np.int64), backend=backend)
    assert y[0] == 0
    assert y.tolist() == exact_map(scores, edges, weights).tolist()


# --------------------------------------------------------------------------- #
# ICM and exact_map                                                           #
# --------------------------------------------------------------------------- #
@HYP
@given(problem=potts_problems(max_nodes=8))
def test_icm_is_a_monotone_deterministic_local_optimum(problem):
    scores, edges, weights = problem
    y = icm(scores, edges, weights)
    np.testing.assert_array_equal(y, icm(scores, edges, weights))
    value = potts_energy(scores, edges, weights, y)
    assert value >= potts_energy(scores, edges, weights, argmax_init(scores)) - 1e-9
    for s in range(len(y)):
        for label in np.flatnonzero(np.isfinite(scores[s])):
            z = y.copy()
            z[s] = label
            assert potts_energy(scores, edges, weights, z) <= value + 1e-9


@settings(max_examples=40, deadline=None)
@given(problem=potts_problems(max_nodes=5, max_labels=3))
def test_exact_map_matches_itertools(problem):
    scores, edges, weights = problem
    y = exact_map(scores, edges, weights)
    assert potts_energy(scores, edges, weights, y) == pytest.approx(
        exact_optimum_itertools(scores, edges, weights)
    )


def test_exact_map_counts_only_allowed_labels():
    scores = np.zeros((17, 2))
    scores[:, 1] = -np.inf
    scores[0, 1] = 1.0  # 2 allowed labellings despite 2**17 total
    assert exact_map(scores, np.zeros((0, 2), dtype=np.int64), np.zeros(0)).tolist() == (
        [1] + [0] * 16
    )


# --------------------------------------------------------------------------- #
# Validation                                                                  #
# --------------------------------------------------------------------------- #
S3 = np.array([[0.0, 1.0], [2.0, 0.0], [0.5, 0.5]])
E3 = np.array([[0, 1], [1, 2]])
W3 = np.array([1.0, 1.0])


def _with(**kwargs):
    args = {"scores": S3, "edges": E3, "edge_weights": W3}
    args.update(kwargs)
    return args


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (_with(scores=np.zeros(3)), r"scores must have shape \(S, L\).*got shape \(3,\)"),
        (_with(scores=np.zeros((3, 0))), r"scores must have shape.*got shape \(3, 0\)"),
        (_with(scores=S3.astype(complex)), r"scores must be a real float array.*complex"),
        (
            _with(scores=np.where(np.eye(3, 2) > 0, np.nan, S3)),
            r"scores must not contain NaN.*scores\[0, 0\]",
        ),
        (_with(scores=np.where(np.eye(3, 2) > 0, np.inf, S3)), r"\+inf at scores\[0, 0\]"),
        (
            _with(scores=np.array([[0.0, 1.0], [-np.inf, -np.inf], [0.0, 0.0]])),
            r"row 1 \(node 1\) is all -inf",
        ),
        (_with(edges=np.array([0, 1])), r"edges must have shape \(E, 2\), got shape \(2,\)"),
        (_with(edges=E3.astype(float)), r"edges must be an integer array.*float64"),
        (
            _with(edges=np.array([[0, 1], [1, 3]])),
            (
                r"edges must index nodes in \[0, 3\).*"
                r"edges\[1\] = \[1, 3\]"
            ),
        ),
        (_with(edges=np.array([[0, 1], [-1, 2]])), r"edges\[1\] = \[-1, 2\]"),
        (_with(edges=np.array([[0, 1], [2, 2]])), r"self-loops.*edges\[1\] = \[2, 2\]"),
        (
            _with(edges=np.array([[0, 1], [1, 0]])),
            (
                r"each undirected edge once.*"
                r"edges\[1\] = \[1, 0\]"
            ),
        ),
        (
            _with(edge_weights=np.ones(3)),
            (
                r"edge_weights must have shape \(E,\) = \(2,\), "
                r"got shape \(3,\)"
            ),
        ),
        (_with(edge_weights=1.0), r"edge_weights must have shape.*scalar"),
        (_with(edge_weights=np.array([1.0, np.inf])), r"edge_weights\[1\] = inf"),
        (
            _with(edge_weights=np.array([1.0, -0.5])),
            (
                r"non-submodular.*edge_weights\[1\] = "
                r"-0.5 on edge \[1, 2\]"
            ),
        ),
        (_with(init=np.array([0, 1])), r"init must have shape \(S,\) = \(3,\), got shape"),
        (_with(init=np.array([0.0, 1.0, 0.0])), r"init must be an integer array"),
        (_with(init=np.array([0, 2, 0])), r"init must be labels in \[0, 2\), got init\[1\] = 2"),
        (
            _with(
                scores=np.array([[0.0, -np.inf], [0.0, 0.0], [0.0, 0.0]]), init=np.array([1, 0, 0])
            ),
            r"allowed labels only.*init\[0\] = 1.*= -inf",
        ),
        (
            _with(backend="networkx"),
            (
                r"backend must be one of \['pymaxflow', 'scipy'\], "
                r"got 'networkx'"
            ),
        ),
        (_with(max_cycles=0), r"max_cycles: expected an integer >= 1, got 0"),
    ],
)
def test_alpha_expansion_rejects(kwargs, match):
    with pytest.raises(ValueError, match=match):
        alpha_expansion(**kwargs)


def test_expansion_move_rejects_bad_alpha():
    with pytest.raises(ValueError, match=r"alpha must be a label in \[0, 2\), got 5"):
        expansion_move(S3, E3, W3, np.array([0, 0, 0]), 5)


def test_potts_energy_rejects_bad_labels():
    with pytest.raises(ValueError, match=r"labels must be labels in \[0, 2\), got labels\[2\]"):
        potts_energy(S3, E3, W3, np.array([0, 0, 7]))


def test_icm_rejects_bad_max_iters():
    with pytest.raises(ValueError, match=r"max_iters: expected an integer >= 1, got -1"):
        icm(S3, E3, W3, max_iters=-1)


def test_icm_rejects_negative_weights():
    with pytest.raises(ValueError, match=r"edge_weights must be non-negative"):
        icm(S3, E3, np.array([-1.0, 0.0]))


def test_exact_map_refuses_large_problems():
    with pytest.raises(
        ValueError,
        match=r"would enumerate 1024 labellings of 10 nodes.*"
        r"max_labellings=1000",
    ):
        exact_map(
            np.zeros((10, 2)), np.zeros((0, 2), dtype=np.int64), np.zeros(0), max_labellings=1000
        )


# --------------------------------------------------------------------------- #
# Size                                                                        #
# --------------------------------------------------------------------------- #
@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
def test_large_grid_matches_fastmin(backend, rng):
    height, width, n_labels = 100, 100, 4
    edges = grid_edges(height, width)
    weights = np.full(len(edges), 0.8)
    scores = rng.normal(size=(height * width, n_labels))
    theirs = (
        maxflow.fastmin.aexpansion_grid(
            -scores.reshape(height, width, n_labels), 0.8 * (1 - np.eye(n_labels))
        )
        .ravel()
        .astype(np.int64)
    )
    ours = alpha_expansion(scores, edges, weights, backend=backend)
    assert (
        potts_energy(scores, edges, weights, ours)
        >= potts_energy(scores, edges, weights, theirs) - 1e-6
    )


def test_scipy_backend_handles_subnormal_costs():
    """Found by Hypothesis: a subnormal cost made the quantum q = C / 2**30 underflow to 0."""
    problem = (
        np.array([0.0, 0.0]),
        np.array([-5e-324, 1.0]),
        np.array([], dtype=np.int64),
        np.array([], dtype=np.int64),
        np.array([], dtype=np.float64),
    )
    x = solve_binary_scipy(*problem)
    assert binary_energy(*problem, x) <= best_binary_bruteforce(*problem)


# --------------------------------------------------------------------------- #
# Numerics: wide score ranges, ties, range limits, fuzzing                    #
# --------------------------------------------------------------------------- #
def gain_fsum(scores, edges, weights, y_from, y_to):
    """F(y_to) - F(y_from) summed exactly (math.fsum) over the nodes and edges that differ."""
    nodes = np.flatnonzero(y_from != y_to)
    terms = [scores[s, y_to[s]] for s in nodes] + [-scores[s, y_from[s]] for s in nodes]
    for (i, j), w in zip(edges.tolist(), weights.tolist(), strict=False):
        terms.append(w * (float(y_to[i] == y_to[j]) - float(y_from[i] == y_from[j])))
    return math.fsum(terms)


def test_one_huge_score_does_not_hide_small_improvements():
    """Issue 10: a tolerance relative to the whole problem (1e13) swallowed O(1) moves."""
    # a 3x3 grid, 2 labels: every node prefers label 0 by 0.3 except node 4 (1e13 on label 1);
    # w = 1 smooths label 1 (which node 4 must keep) over the grid: all-1 scores 12 (edges)
    # - 8 * 0.3 more than the argmax labelling's 8 * 0.3 + 8 (the edges among the 0 nodes).
    edges = grid_edges(3, 3)
    weights = np.ones(len(edges))
    scores = np.tile([0.3, 0.0], (9, 1))
    scores[4] = [0.0, 1e13]
    y_star = exact_map(scores, edges, weights)
    assert y_star.tolist() == [1] * 9
    assert gain_fsum(scores, edges, weights, argmax_init(scores), y_star) == pytest.approx(1.6)
    for backend in BACKENDS:
        y = alpha_expansion(scores, edges, weights, backend=backend)
        assert y.tolist() == y_star.tolist()


@pytest.mark.parametrize("backend", BACKENDS)
@HYP
@given(
    problem=potts_problems(max_nodes=7, min_labels=2, max_labels=2, forbid=False),
    exponents=arrays(np.float64, (7, 2), elements=st.floats(-3, 13)),
)
def test_two_labels_exact_with_scores_spanning_1e_minus3_to_1e13(backend, problem, exponents):
    """Two labels: exact optimum up to the tie charges of the nodes that differ from it."""
    scores, edges, weights = problem
    n = len(scores)
    scores = np.sign(scores) * 10.0 ** exponents[:n]
    y = alpha_expansion(scores, edges, weights, backend=backend)
    y_star = exact_map(scores, edges, weights)
    deg = np.bincount(edges.ravel(), np.repeat(weights, 2), minlength=n)
    differ = y != y_star
    slack = 2 * mrf.DEFAULT_TIE_RTOL * float((np.abs(scores).sum(axis=1) + deg)[differ].sum())
    if backend == "scipy":  # integer capacities: the cut bound, per move, relative to U
        slack += 1e-8 * float((np.abs(scores).sum(axis=1) + deg)[differ].sum())
    assert gain_fsum(scores, edges, weights, y, y_star) <= slack + 1e-12


def test_ulp_ties_are_broken_the_same_way():
    """Exact-arithmetic ties perturbed by a few ulps give the same labelling (issue 10)."""
    rng = np.random.default_rng(7)
    edges = grid_edges(6, 6)
    weights = np.full(len(edges), 0.5)
    # plateaus of equal scores: 4 labels, values from a small set, so many exact ties
    base = rng.choice([-1.0, -0.5, 0.1, 0.25], size=(36, 4)) * 3.1
    for backend in BACKENDS:
        ref = alpha_expansion(base, edges, weights, backend=backend)
        for k in range(20):
            noise = rng.integers(-4, 5, size=base.shape) * np.spacing(np.abs(base))
            got = alpha_expansion(base + noise, edges, weights, backend=backend)
            assert got.tolist() == ref.tolist(), (backend, k)


def test_scipy_backend_range_limit_is_a_value_error():
    problem = (
        np.zeros(2),
        np.array([1.7e308, -1.7e308]),
        np.array([0]),
        np.array([1]),
        np.array([1.7e308]),
    )
    with pytest.raises(ValueError, match=r"scipy backend: capacities beyond the float64 range"):
        solve_binary_scipy(*problem)
    scores = np.array([[1e308, 0.0], [0.0, 1e308]])
    for backend in BACKENDS:
        with pytest.raises(ValueError, match=r"within the float64 range.*rescale"):
            alpha_expansion(scores, np.array([[0, 1]]), np.array([1e308]), backend=backend)


def test_alpha_expansion_rejects_bad_tie_rtol():
    with pytest.raises(ValueError, match=r"tie_rtol must be a float in \[0, 1e-3\), got -1"):
        alpha_expansion(S3, E3, W3, tie_rtol=-1)


any_floats = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=300, deadline=None)
@given(
    scores=st.one_of(
        arrays(np.float64, st.tuples(st.integers(0, 5), st.integers(0, 4)), elements=any_floats),
        arrays(np.int64, st.tuples(st.integers(1, 4), st.integers(1, 3))),
        st.lists(any_floats, max_size=4),
        st.none(),
        st.text(max_size=3),
    ),
    edges=st.one_of(
        arrays(
            np.int64, st.tuples(st.integers(0, 6), st.integers(1, 3)), elements=st.integers(-2, 6)
        ),
        arrays(np.float64, (2, 2), elements=any_floats),
        st.lists(st.integers(), max_size=3),
    ),
    weights=st.one_of(
        arrays(np.float64, st.integers(0, 6), elements=any_floats), any_floats, st.none()
    ),
    init=st.one_of(st.none(), arrays(np.int64, st.integers(0, 5), elements=st.integers(-1, 4))),
    backend=st.sampled_from(["pymaxflow", "scipy", "bogus"]),
    max_cycles=st.one_of(st.integers(-1, 3), st.floats(allow_nan=True)),
    tie_rtol=st.one_of(st.just(mrf.DEFAULT_TIE_RTOL), any_floats),
)
def test_fuzzed_alpha_expansion_raises_only_value_or_type_errors(
    scores, edges, weights, init, backend, max_cycles, tie_rtol
):
    try:
        y = alpha_expansion(
            scores,
            edges,
            weights,
            init=init,
            backend=backend,
            max_cycles=max_cycles,
            tie_rtol=tie_rtol,
        )
    except (ValueError, TypeError) as exc:
        assert str(exc)  # a message, not a bare exception
        return
    s = np.asarray(scores, dtype=np.float64)
    assert y.shape == (s.shape[0],)
    assert np.all(np.isfinite(s[np.arange(len(y)), y]))  # only allowed labels


@pytest.mark.parametrize("backend", BACKENDS)
@settings(max_examples=40, deadline=None)
@given(
    problem=potts_problems(max_nodes=6, min_labels=3, max_labels=3, forbid=False),
    exponents=arrays(np.float64, (6, 3), elements=st.floats(-3, 13)),
)
def test_no_improving_expansion_with_scores_spanning_1e_minus3_to_1e13(backend, problem, exponents):
    """The converged labelling admits no expansion improving (1) beyond its tie charges (the
    premise of the factor-2 bound), with gains summed exactly (math.fsum)."""
    scores, edges, weights = problem
    n = len(scores)
    scores = np.sign(scores) * 10.0 ** exponents[:n]
    y = alpha_expansion(scores, edges, weights, backend=backend)
    deg = np.bincount(edges.ravel(), np.repeat(weights, 2), minlength=n)
    for alpha in range(3):
        for z in expansion_candidates(scores, y, alpha):
            switched = z != y
            slack = mrf.DEFAULT_TIE_RTOL * float(
                (np.abs(scores[np.arange(n), y]) + np.abs(scores[:, alpha]) + deg)[switched].sum()
            )
            if backend == "scipy":
                slack += 1e-8 * float((np.abs(scores).sum(axis=1) + deg)[switched].sum())
            assert gain_fsum(scores, edges, weights, y, z) <= slack + 1e-12


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"backend": "bogus"}, r"backend must be one of \['pymaxflow', 'scipy'\], got 'bogus'"),
        ({"max_cycles": 0}, r"max_cycles: expected an integer >= 1, got 0"),
        ({"max_cycles": True}, r"max_cycles: expected an integer >= 1, got True"),
        ({"tie_rtol": 0.1}, r"tie_rtol must be a float in \[0, 1e-3\)"),
    ],
)
def test_alpha_expansion_options_are_checked_without_solving(kwargs, match):
    """The same checks (and messages) as a solve, available before one (for constructors)."""
    from salnet.planning.mrf import check_alpha_expansion_options

    with pytest.raises(ValueError, match=match):
        check_alpha_expansion_options(**kwargs)
    with pytest.raises(ValueError, match=match):
        alpha_expansion(np.zeros((2, 2)), [(0, 1)], [1.0], **kwargs)
    assert check_alpha_expansion_options("scipy", 3.0, 0.0) == ("scipy", 3, 0.0)


# --------------------------------------------------------------------------- #
# The exact tie rule (issue 18): merged labels, trimmed cuts, exact acceptance #
# --------------------------------------------------------------------------- #
@HYP
@given(
    scores=arrays(
        np.float64,
        st.tuples(st.integers(1, 5), st.integers(1, 5)),
        elements=st.sampled_from([-np.inf, -3.0, -1.0, 0.0, 0.5, 2.0, 1e13]),
    ),
    ulps=st.integers(0, 8),
)
def test_merge_ties_makes_near_equal_scores_bitwise_equal(scores, ulps):
    """Brute force over each row's pairs: scores within the tolerance of their group's lead end
    equal, order is kept, nothing moves by more than the tolerance, -inf stays, idempotent."""
    sign = np.sign(np.sin(np.arange(scores.size))).reshape(scores.shape)
    finite = np.isfinite(scores)
    noisy = scores + np.where(finite, ulps * np.spacing(np.abs(scores)) * sign, 0.0)
    merged = mrf._merge_ties(noisy, mrf.DEFAULT_TIE_RTOL)
    assert np.array_equal(np.isneginf(merged), np.isneginf(noisy))
    tol = mrf.DEFAULT_TIE_RTOL * 2 * np.abs(np.where(finite, noisy, 0.0)).max(initial=0.0)
    moved = np.abs(merged[finite] - noisy[finite])
    assert np.all(moved <= tol)
    for row, m in zip(scores, merged, strict=False):
        for a, b in itertools.combinations(range(len(row)), 2):
            if np.isfinite(row[a]) and np.isfinite(row[b]):
                # equal before the noise <=> bitwise equal after merging (the values are far
                # apart otherwise)
                assert (row[a] == row[b]) == (m[a] == m[b])
    assert np.array_equal(mrf._merge_ties(merged, mrf.DEFAULT_TIE_RTOL), merged)
    assert mrf._merge_ties(noisy, 0.0) is noisy


def charged_minimum_bruteforce(cost1, pi, pj, pw, charge):
    """min over x of B(x) + charge . x, by enumeration."""
    zeros = np.zeros(len(cost1))
    return min(
        binary_energy(zeros, cost1 + charge, pi, pj, pw, np.array(x, dtype=bool))
        for x in itertools.product([False, True], repeat=len(cost1))
    )


@pytest.mark.parametrize("backend", BACKENDS)
@HYP
@given(problem=potts_problems(max_nodes=7), data=st.data())
def test_trimmed_cut_is_the_charged_optimum(backend, problem, data):
    """The uncharged cut re-solved with the charges on its switching nodes only (the PyMaxflow
    flow resumed, or the scipy subgraph) is optimal for the problem charged everywhere:
    the submodular nesting of minimisers, checked by enumeration."""
    scores, edges, weights = problem
    labels = np.array(
        [data.draw(st.sampled_from(np.flatnonzero(np.isfinite(r)).tolist())) for r in scores]
    )
    alpha = data.draw(st.integers(0, scores.shape[1] - 1))
    rtol = data.draw(st.sampled_from([1e-11, 1e-4, 0.05 * 1e-3 * 19]))  # up to ~1e-3
    g = mrf._Graph.of(len(scores), edges, weights)
    ex = mrf._Expansion(scores, g, labels, mrf.BACKENDS[backend], rtol)
    active, d, pair_w = ex.problem(alpha)
    moved = ex.move(alpha)
    x = np.zeros(len(scores), dtype=bool) if moved is None else moved[0]
    # the uncharged cut and the charges the trim puts on its switching nodes (0 elsewhere)
    plain = mrf._Expansion(scores, g, labels, mrf.BACKENDS[backend], 0.0).move(alpha)
    charge = np.zeros(len(scores))
    if plain is not None:
        nodes_x, _, charge_x, _ = ex.trim_problem(plain[0], alpha, d, pair_w)
        charge[nodes_x] = charge_x
    nodes = np.flatnonzero(active)
    both = active[g.ei] & active[g.ej]
    local = np.cumsum(active) - 1
    pi, pj, pw = local[g.ei[both]], local[g.ej[both]], pair_w[both]
    best = charged_minimum_bruteforce(d[nodes], pi, pj, pw, charge[nodes])
    got = binary_energy(np.zeros(len(nodes)), d[nodes] + charge[nodes], pi, pj, pw, x[nodes])
    slack = 1e-9 + 4e-9 * magnitude(scores, weights)
    assert got <= best + slack  # the returned move (or none) attains the charged optimum
    assert not (x & ~active).any()


# --------------------------------------------------------------------------- #
# The lean moves (issue 18, small grids): same cuts and decisions, cheaper     #
# --------------------------------------------------------------------------- #
def merge_ties_reference(scores, tie_rtol):
    """The tie merge written out per row in plain Python (groups led by their largest score)."""
    out = scores.copy()
    for row, merged in zip(scores, out, strict=False):
        order = sorted(range(len(row)), key=lambda k: -row[k])
        lead = None
        for k in order:
            v = row[k]
            near = lead is not None and v > -np.inf and v != lead
            if near and lead - v <= tie_rtol * (abs(lead) + abs(v)):
                merged[k] = lead
                continue
            if lead is None or v != lead:
                lead = v
    return out


@HYP
@given(
    scores=arrays(
        np.float64,
        st.tuples(st.integers(1, 6), st.integers(1, 5)),
        elements=st.sampled_from([-np.inf, -3.0, -1.0, -0.0, 0.0, 0.5, 2.0, 1e13]),
    ),
    ulps=arrays(np.int64, 30, elements=st.integers(-6, 6)),
    tie_rtol=st.sampled_from([mrf.DEFAULT_TIE_RTOL, 1e-15, 1e-4]),
)
def test_merge_ties_quick_test_agrees_with_the_reference(scores, ulps, tie_rtol):
    """The quick no-merge test (sorted neighbours) returns the input itself exactly when the
    reference merges nothing, and otherwise the merge equals the reference bitwise."""
    noise = ulps[: scores.size].reshape(scores.shape) if scores.size <= 30 else 0
    finite = np.isfinite(scores)
    noisy = np.where(finite, scores + noise * np.spacing(np.abs(scores)), scores)
    ref = merge_ties_reference(noisy, tie_rtol)
    got = mrf._merge_ties(noisy, tie_rtol)
    assert np.array_equal(got, ref)
    assert (got is noisy) == bool(np.array_equal(ref, noisy))


def charged_subproblem(ex, x, alpha, d, pair_w):
    """The trim's binary problem (2) on the switching nodes, as the trim poses it."""
    nodes, own, charge, inner = ex.trim_problem(x, alpha, d, pair_w)
    local = np.cumsum(x) - 1
    return nodes, own + charge, local[ex.g.ei[inner]], local[ex.g.ej[inner]], pair_w[inner]


@st.composite
def near_tie_problems(draw, max_nodes=8):
    """Potts problems whose scores and weights differ by ~1e-4 relative: with tie_rtol ~1e-3
    the trim's charge decides between near-optimal cuts (and removes nodes)."""
    n = draw(st.integers(1, max_nodes))
    n_labels = draw(st.integers(2, 3))
    values = [-1.0, 0.0, 0.0, 0.5, 0.5 + 2e-4, 1.0, 1.0 + 1e-4, -np.inf]
    scores = draw(arrays(np.float64, (n, n_labels), elements=st.sampled_from(values)))
    scores[:, 0] = np.where(np.isfinite(scores[:, 0]), scores[:, 0], 0.0)
    pairs = list(itertools.combinations(range(n), 2))
    chosen = draw(st.lists(st.sampled_from(pairs), unique=True)) if pairs else []
    edges = np.array(chosen, dtype=np.int64).reshape(-1, 2)
    weights = draw(
        arrays(np.float64, (len(edges),), elements=st.sampled_from([0.5, 1.0, 1.0 + 3e-4]))
    )
    return scores, edges, weights


@pytest.mark.parametrize("backend", BACKENDS)
@HYP
@given(problem=st.one_of(potts_problems(max_nodes=8), near_tie_problems()), data=st.data())
def test_trim_is_the_minimal_charged_minimiser_and_its_bound_is_the_excess_sign(
    backend, problem, data
):
    """By enumeration of every subset of the uncharged cut: the trim (with its max-flow-free
    shortcuts) returns the minimiser of the charged subproblem wherever every other subset is
    worse by more than round-off; and whenever its gain bound
    accepts a move, the move's exact gain (math.fsum of the changed terms) exceeds tie_rtol
    times its terms, i.e. the full excess test accepts it too."""
    scores, edges, weights = problem
    labels = np.array(
        [data.draw(st.sampled_from(np.flatnonzero(np.isfinite(r)).tolist())) for r in scores]
    )
    alpha = data.draw(st.integers(0, scores.shape[1] - 1))
    rtol = data.draw(st.sampled_from([mrf.DEFAULT_TIE_RTOL, 1e-4, 9.5e-4, 9.5e-4]))
    g = mrf._Graph.of(len(scores), edges, weights)
    ex = mrf._Expansion(scores, g, labels, mrf.BACKENDS[backend], rtol)
    _, d, pair_w = ex.problem(alpha)
    plain = mrf._Expansion(scores, g, labels, mrf.BACKENDS[backend], 0.0).move(alpha)
    if plain is None:
        return
    x = plain[0]
    got, margin = ex._trim(x.copy(), alpha, d, pair_w)
    got = np.zeros_like(x) if got is None else got
    nodes, cost1, li, lj, pw = charged_subproblem(ex, x, alpha, d, pair_w)
    zeros = np.zeros(len(nodes))
    values = {
        sub: binary_energy(zeros, cost1, li, lj, pw, np.array(sub, dtype=bool))
        for sub in itertools.product([False, True], repeat=len(nodes))
    }
    best = min(values.values())
    slack = 1e-9 * magnitude(scores, weights)
    minimisers = [np.array(s, dtype=bool) for s, v in values.items() if v <= best + slack]
    if len(minimisers) == 1:  # (several within round-off: any of them is a valid cut)
        assert np.array_equal(got[nodes], minimisers[0])
        assert not got[~x].any()
    if margin > 0.0:
        assert np.array_equal(got, x)
        y_to = np.where(x, alpha, labels)
        gain = gain_fsum(scores, edges, weights, labels, y_to)
        touched = x[edges[:, 0]] | x[edges[:, 1]] if len(edges) else np.zeros(0, dtype=bool)
        scale = math.fsum(
            np.abs(scores[x, alpha]).tolist()
            + np.abs(scores[x, labels[x]]).tolist()
            + weights[touched].tolist()
        )
        assert gain > rtol * scale
        assert ex.excess(x, alpha) > 0.0


@HYP
@given(problem=potts_problems(max_nodes=8), data=st.data())
def test_set_labels_in_place_equals_a_fresh_expansion(problem, data):
    """After an accepted move the caches updated in place are bitwise those of a new run."""
    scores, edges, weights = problem
    labels = np.array(
        [data.draw(st.sampled_from(np.flatnonzero(np.isfinite(r)).tolist())) for r in scores]
    )
    alpha = data.draw(st.integers(0, scores.shape[1] - 1))
    g = mrf._Graph.of(len(scores), edges, weights)
    ex = mrf._Expansion(scores, g, labels.copy(), solve_binary_pymaxflow, 1e-11)
    x = data.draw(arrays(np.bool_, len(scores))) & np.isfinite(scores[:, alpha])
    y = ex.y
    y[x] = alpha
    ex.set_labels(y, (x, alpha))
    fresh = mrf._Expansion(scores, g, y.copy(), solve_binary_pymaxflow, 1e-11)
    for name in ("same", "pair_w", "half_other", "half_n", "s_cur", "abs_cur"):
        a, b = getattr(ex, name), getattr(fresh, name)
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), name


def ulp_tie_grid(rng, height, width, values, n_labels, weight):
    """A grid whose scores tie exactly in many places, each perturbed by a few ulps."""
    edges = grid_edges(height, width)
    base = rng.choice(values, size=(height * width, n_labels))
    noise = rng.integers(-4, 5, size=base.shape) * np.spacing(np.abs(base))
    return base, base + noise, edges, np.full(len(edges), weight)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("tie_rtol", [0.0, mrf.DEFAULT_TIE_RTOL])
def test_exact_tie_instances_terminate_without_cycling(backend, tie_rtol, caplog):
    """Plateaus of exactly tied labels (with ulp noise): without the old charge the expansion
    cycled between two labellings with ~1e-12 flow-value gains. Every accepted move now raises
    (1) strictly (exact sign), so the energies over max_cycles = 1, 2, ... strictly increase
    until the labelling is fixed, and the run ends by convergence, not at max_cycles."""
    rng = np.random.default_rng(18)
    for k in range(6):
        _, scores, edges, weights = ulp_tie_grid(
            rng, 7, 8, [0.0, 0.0, 0.0, 1.3, -0.7], 4, [0.5, 0.9, 1.3][k % 3]
        )
        if tie_rtol == 0.0:
            # exact values as each node's own set, so ties are bitwise: merging cannot help
            scores = np.round(scores, 1)
        y_prev = None
        values = []
        for cycles in range(1, 8):
            y = alpha_expansion(
                scores, edges, weights, backend=backend, max_cycles=cycles, tie_rtol=tie_rtol
            )
            values.append(gain_fsum(scores, edges, weights, argmax_init(scores), y))
            if y_prev is not None and np.array_equal(y, y_prev):
                break
            y_prev = y
        else:
            pytest.fail("the labelling still changed after 7 cycles")
        assert all(b > a for a, b in itertools.pairwise(values[:-1])), values
        with caplog.at_level(logging.INFO, logger="salnet.planning.mrf"):
            caplog.clear()
            alpha_expansion(scores, edges, weights, backend=backend, tie_rtol=tie_rtol)
        assert "max_cycles" not in caplog.text


@pytest.mark.parametrize("backend", BACKENDS)
def test_exact_tie_instances_are_deterministic_and_expansion_optimal(backend):
    """Small tie-heavy grids: no expansion move (enumerated) improves the labelling beyond its
    tie tolerance, and with PyMaxflow the labelling is the same under every ulp perturbation
    of the scores. (The scipy backend rounds capacities to ~1e-9 of the move's scale, above
    the tie tolerance, so near-ties of sets can go either way there.)"""
    rng = np.random.default_rng(1812)
    for _ in range(4):
        base, _, edges, weights = ulp_tie_grid(rng, 3, 4, [0.0, 0.0, 0.6, -0.45], 3, 0.3)
        ref = alpha_expansion(base, edges, weights, backend=backend)
        for _ in range(5 if backend == "pymaxflow" else 0):
            noise = rng.integers(-4, 5, size=base.shape) * np.spacing(np.abs(base))
            got = alpha_expansion(base + noise, edges, weights, backend=backend)
            assert got.tolist() == ref.tolist()
        deg = np.bincount(edges.ravel(), np.repeat(weights, 2), minlength=len(base))
        n = len(base)
        for alpha in range(3):
            for z in expansion_candidates(base, ref, alpha):
                switched = z != ref
                terms = (np.abs(base[np.arange(n), ref]) + np.abs(base[:, alpha]) + deg)[switched]
                slack = mrf.DEFAULT_TIE_RTOL * float(terms.sum())
                if backend == "scipy":
                    slack += 1e-8 * float((np.abs(base).sum(axis=1) + deg)[switched].sum())
                assert gain_fsum(base, edges, weights, ref, z) <= slack + 1e-12
