"""Tests for salnet.envs.gridworld: maps, dynamics, expert, noise, MDP assembly, figures."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from salnet.envs import gridworld as gw
from salnet.model.likelihood import policy_values

N, S_, E, W = range(4)


@pytest.fixture(scope="module")
def train() -> gw.GridLayout:
    return gw.load_shipped_map("train")


def exact_values(T: np.ndarray, reward: np.ndarray, policies: np.ndarray, gamma: float):
    """V^pi = (I - gamma P_pi)^-1 r for a batch of deterministic policies (B, S)."""
    S = T.shape[0]
    P = T[np.arange(S), policies]  # (B, S, S)
    r = np.broadcast_to(reward, policies.shape)[..., None]
    return np.linalg.solve(np.eye(S) - gamma * P, r)[..., 0]


def reference_transitions(H: int, W_: int, slip: float) -> np.ndarray:
    """Loop-based ground truth for transition_matrix."""
    S = H * W_
    T = np.zeros((S, 4, S))
    moves = [(-1, 0), (1, 0), (0, 1), (0, -1)]
    for r in range(H):
        for c in range(W_):
            for a in range(4):
                for d, (dr, dc) in enumerate(moves):
                    nr, nc = min(max(r + dr, 0), H - 1), min(max(c + dc, 0), W_ - 1)
                    T[r * W_ + c, a, nr * W_ + nc] += (1 - slip) * (a == d) + slip / 4
    return T


# ---------------------------------------------------------------------------- maps
def test_parse_map_comments_blank_lines_and_crlf():
    text = "; a comment\r\n\r\n.#G\r\n  ; indented comment\n#..   \n\n"
    lay = gw.parse_map(text)
    assert lay.shape == (2, 3) and lay.num_states == 6
    np.testing.assert_array_equal(lay.bad, [[False, True, False], [True, False, False]])
    np.testing.assert_array_equal(lay.goal, [[False, False, True], [False, False, False]])
    assert lay.name == "<string>"
    assert gw.parse_map(gw.format_map(lay)) == lay


def test_parse_map_ragged_rows():
    with pytest.raises(ValueError, match=r"^m:3:4: ragged rows: this row has 4 cells, expected 3"):
        gw.parse_map("..G\n; c\n....\n", name="m")
    with pytest.raises(ValueError, match=r"^<string>:2:3: ragged.*end of line"):
        gw.parse_map("..G\n..\n")


def test_parse_map_unknown_character():
    with pytest.raises(ValueError, match=r"^<string>:2:2: unknown character 'x'; expected one of"):
        gw.parse_map("..G\n.x.\n")
    with pytest.raises(ValueError, match=r"<string>:1:2: unknown character ' '"):
        gw.parse_map(". G\n")


def test_parse_map_no_goal_and_empty():
    with pytest.raises(ValueError, match=r"^m: no goal cell 'G' in the 2x2 map"):
        gw.parse_map("..\n.#\n", name="m")
    with pytest.raises(ValueError, match=r"^m: empty map"):
        gw.parse_map("; only a comment\n\n   \n", name="m")
    with pytest.raises(ValueError, match=r"empty map"):
        gw.parse_map("")


def test_load_map_missing_file_and_errors_name_the_file(tmp_path):
    missing = tmp_path / "nope.txt"
    with pytest.raises(FileNotFoundError, match="nope.txt"):
        gw.load_map(missing)
    bad = tmp_path / "bad.txt"
    bad.write_text("..G\n.?.\n")
    with pytest.raises(ValueError, match=r"bad\.txt:2:2: unknown character '\?'"):
        gw.load_map(bad)
    good = tmp_path / "good.txt"
    good.write_text("G#\n..\n")
    assert gw.load_map(str(good)).name == str(good)
    with pytest.raises(ValueError, match="unknown map"):
        gw.load_shipped_map("nonexistent")


def test_layout_validation():
    with pytest.raises(ValueError, match=r"cell \(0, 0\) is both bad and a goal"):
        gw.GridLayout(bad=np.ones((1, 2), bool), goal=np.array([[True, False]]))
    with pytest.raises(ValueError, match="no goal cell"):
        gw.GridLayout(bad=np.zeros((2, 2), bool), goal=np.zeros((2, 2), bool))
    with pytest.raises(ValueError, match=r"one shape, got \(2, 2\) and \(2, 3\)"):
        gw.GridLayout(bad=np.zeros((2, 2), bool), goal=np.ones((2, 3), bool))


@pytest.mark.parametrize("name", gw.SHIPPED_MAPS)
def test_shipped_maps(name):
    lay = gw.load_shipped_map(name)
    assert lay.shape == (10, 25)
    labels, n = ndimage.label(lay.bad)
    assert n == 2, "two large bad regions"
    assert min(np.bincount(labels.ravel())[1:]) >= 20
    assert 1 <= lay.goal.sum() <= 4
    assert gw.parse_map(gw.format_map(lay)) == lay


def test_shipped_test_maps_differ_from_train(train):
    for name in ("test1", "test2"):
        lay = gw.load_shipped_map(name)
        assert not np.array_equal(lay.bad, train.bad)
        assert not (lay.goal & train.goal).any(), "goal elsewhere"


# ---------------------------------------------------------------------------- random layouts
@pytest.mark.parametrize("shape", ["rect", "blob"])
def test_random_layout_reproducible_two_regions_and_goal(shape):
    a = gw.random_layout(10, 25, np.random.default_rng(7), shape=shape)
    b = gw.random_layout(10, 25, np.random.default_rng(7), shape=shape)
    assert a == b and a.shape == (10, 25)
    for seed in range(20):
        lay = gw.random_layout(10, 25, np.random.default_rng(seed), shape=shape)
        _, n = ndimage.label(lay.bad)
        assert n == 2
        assert lay.goal.sum() == 1 and not (lay.goal & lay.bad).any()
        assert 0.1 <= lay.bad.mean() <= 0.45
    others = [gw.random_layout(10, 25, np.random.default_rng(s), shape=shape) for s in (8, 9)]
    assert any(o != a for o in others)


def test_random_layout_options_and_errors(rng):
    lay = gw.random_layout(12, 12, rng, n_regions=3, region_fraction=0.05, goal_size=2)
    assert ndimage.label(lay.bad)[1] == 3 and lay.goal.sum() == 4
    with pytest.raises(ValueError, match="could not place bad region"):
        gw.random_layout(10, 25, rng, region_fraction=0.8, max_tries=20)
    with pytest.raises(ValueError, match="shape must be"):
        gw.random_layout(10, 25, rng, shape="star")  # type: ignore[arg-type]


# ---------------------------------------------------------------------------- transitions
def test_transitions_match_loop_reference_and_rows_sum_to_one():
    for H, W_, slip in [(10, 25, 0.05), (1, 1, 0.3), (2, 3, 0.0), (3, 1, 1.0)]:
        T = gw.transition_matrix(H, W_, slip=slip)
        assert T.shape == (H * W_, 4, H * W_)
        np.testing.assert_allclose(T.sum(-1), 1.0, atol=1e-12)
        np.testing.assert_allclose(T, reference_transitions(H, W_, slip), atol=1e-15)


def test_transitions_slip_probabilities_hand_computed():
    T = gw.transition_matrix(10, 25, slip=0.05)
    hi, lo = 0.9625, 0.0125  # 0.95 + 0.05 / 4 and 0.05 / 4

    def row(s, a):
        return {int(k): round(float(T[s, a, k]), 12) for k in np.flatnonzero(T[s, a])}

    s = 4 * 25 + 10  # interior cell (4, 10)
    assert row(s, N) == {s - 25: hi, s + 25: lo, s + 1: lo, s - 1: lo}
    assert row(s, W) == {s - 25: lo, s + 25: lo, s + 1: lo, s - 1: hi}
    s = 10  # top edge (0, 10): N is clipped, the robot stays
    assert row(s, N) == {s: hi, 35: lo, 11: lo, 9: lo}
    assert row(s, E) == {s: lo, 35: lo, 11: hi, 9: lo}
    s = 0  # top-left corner: N and W are clipped
    assert row(s, N) == {0: 0.975, 25: lo, 1: lo}
    assert row(s, E) == {0: 0.025, 25: lo, 1: hi}
    s = 249  # bottom-right corner (9, 24): S and E are clipped
    assert row(s, S_) == {249: 0.975, 224: lo, 248: lo}
    assert row(s, N) == {249: 0.025, 224: hi, 248: lo}
    with pytest.raises(ValueError, match="slip must lie in"):
        gw.transition_matrix(2, 2, slip=1.5)


# ---------------------------------------------------------------------------- expert
@pytest.mark.parametrize("text", ["..G\n#..\n", "G.#\n#..\n", ".#.\n.#G\n"])
def test_expert_optimal_by_full_enumeration(text):
    lay = gw.parse_map(text)  # 2x3: 4^6 = 4096 policies
    gamma = 0.95
    T = gw.transition_matrix(2, 3, slip=0.05)
    R = gw.state_reward(lay)
    np.testing.assert_array_equal(R, lay.goal.ravel() - 20.0 * lay.bad.ravel())
    pols = np.array(list(itertools.product(range(4), repeat=6)))
    V = exact_values(T, R, pols, gamma)  # (4096, 6)
    expert = gw.expert_policy(lay, discount=gamma)
    v_exp = exact_values(T, R, expert[None], gamma)[0]
    # an optimal policy dominates every policy in every state
    assert np.all(v_exp >= V.max(axis=0) - 1e-9)
    # value iteration's Q agrees with the exact optimum
    q = gw.optimal_q(T, R, gamma)
    np.testing.assert_allclose(q.max(1), V.max(axis=0), atol=1e-9)
    # tie-breaking: the expert is the first (N, S, E, W order) optimal action per state
    q_exact = R[:, None] + gamma * T @ V.max(axis=0)
    for s in range(6):
        best = np.flatnonzero(q_exact[s] >= q_exact[s].max() - 1e-9)
        assert expert[s] == best[0]


def test_expert_no_improving_one_state_deviation_on_shipped_maps():
    gamma = 0.95
    T = gw.transition_matrix(10, 25, slip=0.05)
    for name in gw.SHIPPED_MAPS:
        lay = gw.load_shipped_map(name)
        R = gw.state_reward(lay)
        pi = gw.expert_policy(lay)
        assert pi.shape == (250,) and pi.dtype == np.int64
        V = exact_values(T, R, pi[None], gamma)[0]  # exact linear solve
        Q = R[:, None] + gamma * T @ V
        # policy improvement theorem: no one-state deviation helps <=> pi optimal
        assert np.all(Q[np.arange(250), pi] >= Q.max(1) - 1e-9)
        # tie-breaking is lexicographic within the tolerance
        first = np.argmax(Q >= Q.max(1, keepdims=True) - 1e-9 * np.maximum(1, abs(Q).max()), 1)
        np.testing.assert_array_equal(pi, first)
        # the robot never steps deliberately into a bad region from a free cell
        nxt = T[np.arange(250), pi].argmax(1)
        assert not lay.bad.ravel()[nxt[~lay.bad.ravel()]].any()


def test_expert_tie_breaking_order():
    # 1x3 corridor, goal in the middle: at the goal N and S both stay (clipped) -> N first
    np.testing.assert_array_equal(gw.expert_policy(gw.parse_map(".G.")), [E, N, W])
    # 3x1 column, goal in the middle: E and W both stay -> E first
    np.testing.assert_array_equal(gw.expert_policy(gw.parse_map(".\nG\n.")), [S_, E, N])
    # all-goal grid: every action is optimal up to rounding -> N everywhere
    np.testing.assert_array_equal(gw.expert_policy(gw.parse_map("GGG\nGGG\n")), np.zeros(6))


def test_greedy_actions_relative_ties():
    q = np.array(
        [
            [1.0, 1.0, 0.0, 0.0],
            [0.0, 1.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 5.0],
            [400.0, 400.0 + 1e-8, 0.0, 0.0],  # within 1e-9 relative: a tie
            [1.0, 1.0 + 1e-6, 0.0, 0.0],  # not a tie
        ]
    )
    np.testing.assert_array_equal(gw.greedy_actions(q), [N, S_, W, N, S_])
    np.testing.assert_array_equal(gw.greedy_actions(q, tie_rtol=0.0), [N, S_, W, S_, S_])


def test_optimal_q_validation():
    T = gw.transition_matrix(1, 2)
    with pytest.raises(ValueError, match=r"reward must have shape \(2,\) or \(2, 4\)"):
        gw.optimal_q(T, np.zeros(3), 0.9)
    with pytest.raises(ValueError, match=r"optimal_q: discount: expected a number in \[0, 1\)"):
        gw.optimal_q(T, np.zeros(2), 1.0)
    with pytest.raises(RuntimeError, match="no convergence"):
        gw.optimal_q(T, np.ones(2), 0.9, max_iter=3)


# ---------------------------------------------------------------------------- noise
def test_add_noise_exact_count_pool_and_range(train, rng):
    clean = train.phi2
    noisy = gw.add_noise(train, 0.3, rng)
    pool = ~train.bad
    changed = noisy != clean
    assert changed.sum() == round(0.3 * pool.sum()) == 57
    assert not (changed & ~pool).any(), "bad cells untouched"
    assert np.all((noisy[changed] >= 0) & (noisy[changed] <= 0.2))
    np.testing.assert_array_equal(noisy[~changed], clean[~changed])
    assert np.array_equal(train.phi2, clean), "input not modified"
    # goal cells are in the "free" pool
    full = gw.add_noise(train, 1.0, rng)
    assert (full[train.goal] != 0).all() and (full != clean).sum() == pool.sum()


def test_add_noise_seeded_array_input_and_options(train):
    a = gw.add_noise(train, 0.5, np.random.default_rng(3))
    b = gw.add_noise(train.phi2, 0.5, np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, gw.add_noise(train, 0.5, np.random.default_rng(4)))
    every = gw.add_noise(train, 0.2, np.random.default_rng(0), pool="all", amplitude=0.5)
    assert (every != train.phi2).sum() == 50 and every.max() <= 1.0 and every.min() >= 0.0
    assert (every[train.bad] < 1).any(), "pool='all' may noise bad cells"
    add = gw.add_noise(train, 0.0, np.random.default_rng(0), mode="additive")
    np.testing.assert_array_equal(add, train.phi2)
    add = gw.add_noise(train.phi2, 1.0, np.random.default_rng(0), mode="additive", pool="all")
    assert np.all(add >= train.phi2) and np.all(add <= train.phi2 + 0.2)
    for kw, msg in [
        ({"fraction": 1.5}, "fraction must lie"),
        ({"mode": "gauss"}, "mode must be"),
        ({"pool": "goal"}, "pool must be"),
        ({"amplitude": -1.0}, "amplitude"),
    ]:
        args = {"fraction": 0.1, **kw}
        with pytest.raises(ValueError, match=msg):
            gw.add_noise(train, rng=np.random.default_rng(0), **args)


@settings(max_examples=30, deadline=None)
@given(p=st.floats(0.0, 1.0), seed=st.integers(0, 2**32 - 1), pool=st.sampled_from(["free", "all"]))
def test_add_noise_count_property(p, seed, pool):
    lay = gw.parse_map("..##.\n.G##.\n.....\n")
    out = gw.add_noise(lay, p, np.random.default_rng(seed), pool=pool, amplitude=0.2)
    size = lay.num_states if pool == "all" else int((~lay.bad).sum())
    assert (out != lay.phi2).sum() == round(p * size)  # U[0, 0.2] never hits 0 or 1 exactly
    assert np.all((out == lay.phi2) | ((out >= 0) & (out <= 0.2)))


# ---------------------------------------------------------------------------- MDP
def test_make_gridworld_mdp_defaults(train):
    mdp = gw.make_gridworld_mdp(train)
    assert (mdp.num_states, mdp.num_actions, mdp.num_pairs, mdp.num_features) == (250, 4, 1000, 2)
    assert mdp.num_edges == 10 * 24 + 25 * 9 and mdp.num_edge_features == 1
    assert torch.all(mdp.edge_features == 1)
    assert torch.all(mdp.initial == 1.0) and mdp.discount == 0.95 and mdp.horizon is None
    feats = mdp.features.view(250, 4, 2)
    assert torch.all(feats == feats[:, :1]), "features are action-independent"
    np.testing.assert_array_equal(feats[:, 0, 0].numpy(), train.phi1.ravel())
    np.testing.assert_array_equal(feats[:, 0, 1].numpy(), train.phi2.ravel())
    r = gw.true_reward(train, mdp)
    assert r.shape == (1000,) and r.dtype == torch.float64
    np.testing.assert_array_equal(r.view(250, 4)[:, 0].numpy(), gw.state_reward(train))


def test_make_gridworld_mdp_options(train, rng):
    noisy = gw.add_noise(train, 0.4, rng)
    mdp = gw.make_gridworld_mdp(
        train, phi2=noisy, start="free", initial_scale=1.0, horizon=50, discount=1.0
    )
    np.testing.assert_allclose(mdp.features.view(250, 4, 2)[:, 0, 1].numpy(), noisy.ravel())
    mu0 = mdp.initial.numpy()
    assert abs(mu0.sum() - 1) < 1e-12 and np.all(mu0[train.bad.ravel()] == 0)
    assert mdp.horizon == 50 and mdp.discount == 1.0
    # the true reward ignores the noise
    assert torch.equal(
        gw.true_reward(train, mdp), gw.true_reward(train, gw.make_gridworld_mdp(train))
    )
    free = gw.make_gridworld_mdp(train, start="free")
    assert torch.all(free.initial[torch.from_numpy(~train.bad.ravel())] == 1.0)
    with pytest.raises(ValueError, match=r"phi2: expected shape \(10, 25\)"):
        gw.make_gridworld_mdp(train, phi2=np.zeros((5, 5)))
    with pytest.raises(ValueError, match="start must be"):
        gw.make_gridworld_mdp(train, start="corner")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="true_reward: mdp has 6 states"):
        gw.true_reward(train, gw.make_gridworld_mdp(gw.parse_map("G..\n...")))


def test_mdp_policy_values_match_exact_solve(train):
    mdp = gw.make_gridworld_mdp(train)
    pi = gw.expert_policy(train)
    v = policy_values(mdp, mdp.policy_pairs(pi), gw.true_reward(train, mdp)).numpy()
    T = gw.transition_matrix(10, 25)
    np.testing.assert_allclose(
        v, exact_values(T, gw.state_reward(train), pi[None], 0.95)[0], rtol=1e-9, atol=1e-9
    )


# ---------------------------------------------------------------------------- figure
def test_policy_arrows_figure(train, tmp_path, rng):
    from matplotlib.figure import Figure

    pi = gw.expert_policy(train)
    fig = gw.policy_arrows_figure(train, pi, title="expert")
    assert isinstance(fig, Figure) and fig.axes[0].get_title() == "expert"
    fig.savefig(tmp_path / "expert.png")
    assert (tmp_path / "expert.png").stat().st_size > 0
    host = Figure()
    ax = host.add_subplot()
    out = gw.policy_arrows_figure(
        gw.add_noise(train, 0.3, rng), torch.from_numpy(pi), ax=ax, goal=train.goal
    )
    assert out is host
    with pytest.raises(ValueError, match=r"shape \(250,\)"):
        gw.policy_arrows_figure(train, pi[:10])
