"""Tests of the section 4.2 grasp MDP: layout, hand-solved plans, likelihood vs brute force."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from salnet.envs.grasp.mdp import (
    BITS,
    EIG,
    GATE1,
    GATE2,
    build_grasp_mdp,
    build_label_mdp,
    grasp_demonstrations,
    select_demo_grasps,
)
from salnet.envs.grasp.scene import GraspScene, make_scene
from salnet.model.likelihood import PolicyNeighbourhood
from salnet.planning import make_planner


def tiny_scene(points=None, eig=None, bits=None, n_orient=2) -> GraspScene:
    """A GraspScene built by hand (no simulator); bits (N, O, 30)."""
    pts = (
        np.array([[0.0, 0, 0], [0.01, 0, 0], [0.03, 0, 0], [0.04, 0, 0]])
        if points is None
        else points
    )
    N = len(pts)
    return GraspScene(
        points=np.asarray(pts, float),
        normals=np.tile([0.0, 0.0, 1.0], (N, 1)),
        eigenvalues=np.zeros((N, 3)) if eig is None else np.asarray(eig, float),
        collision=np.zeros((N, n_orient, 30), bool) if bits is None else np.asarray(bits, bool),
        success=None,
        on_handle=None,
        part=None,
        rolls=np.linspace(0, 2 * np.pi, n_orient, endpoint=False),
        cloud=np.asarray(pts, float),
        camera_position=np.array([0.0, 0.0, 1.0]),
        obj=None,
    )


@pytest.fixture(scope="module")
def mug():
    return make_scene("mug", np.random.default_rng(3), n_points=80, n_orient=8)


def test_layered_counts_transitions_features(mug):
    g = build_grasp_mdp(mug)
    mdp, N, O = g.mdp, g.n_points, g.n_orient
    assert (N, O) == (80, 8) and mdp.num_states == 2 + N + N * O and mdp.horizon == 3
    t = mdp.layers()
    assert t[g.s0] == 0 and np.all(t[g.point_states] == 1)
    assert np.all(t[g.point_roll_state(np.arange(N)[:, None], np.arange(O)[None]).ravel()] == 2)
    nva = mdp.num_valid_actions.numpy()
    assert nva[g.s0] == N and np.all(nva[g.point_states] == O + 1)
    assert np.all(nva[1 + N : 1 + N + N * O] == 2) and nva[g.terminal] == 1
    assert mdp.num_pairs == N + N * (O + 1) + N * O * 2 + 1
    # deterministic: one transition of probability 1 per pair
    assert torch.equal(mdp.trans_pair, torch.arange(mdp.num_pairs))
    assert torch.all(mdp.trans_prob == 1)
    ps, pa, f = mdp.pair_state.numpy(), mdp.pair_action.numpy(), mdp.features.numpy()
    nxt = mdp.trans_next.numpy()
    roll = np.isin(ps, g.point_states) & (pa < O)
    close = (pa == g.CLOSE) & (ps > N)  # s0's actions are point indices: exclude s0
    rest = (pa == g.RESTART) & (ps != g.s0)
    assert np.all(nxt[roll] == g.point_roll_state(ps[roll] - 1, pa[roll]))
    assert np.all(nxt[rest | close] == g.terminal)
    assert (
        np.all(f[roll, GATE1] == 1)
        and np.all(f[roll][:, BITS] == 0)
        and np.all(f[roll, GATE2] == 0)
    )
    np.testing.assert_array_equal(f[roll][:, EIG], np.repeat(mug.eigenvalues, O, 0))
    assert np.all(f[close, GATE2] == 1) and np.all(f[close][:, EIG] == 0)
    np.testing.assert_array_equal(f[close][:, BITS], mug.collision.reshape(N * O, 30))
    other = ~roll & ~close
    assert np.all(f[other] == 0)  # s0 (no reward at t = 0), restart and terminal: 0
    assert mdp.initial[g.s0] == 1 and mdp.initial.sum() == 1


def test_edges_point_knn_and_roll_cycle(mug):
    g = build_grasp_mdp(mug, k_points=6, k_orient=2)
    e = g.mdp.edges.numpy()
    N, O = g.n_points, g.n_orient
    pt = np.isin(e, g.point_states).all(1)
    pr = (e >= 1 + N).all(1)
    assert pt.sum() + pr.sum() == len(e) and pt.sum() >= 6 * N / 2
    a, b = e[pr] - 1 - N, None
    i, o = np.divmod(a, O)
    assert np.all(i[:, 0] == i[:, 1])  # roll edges join rolls of one point ...
    assert np.all(np.isin((o[:, 1] - o[:, 0]) % O, [1, O - 1]))  # ... neighbouring on the circle
    assert pr.sum() == N * O
    g2 = build_grasp_mdp(mug, point_roll_edges=True)
    assert g2.mdp.num_edges == len(e) + pt.sum() * O
    del b
    # k_orient = 4 on 8 rolls: the symmetrised angular kNN joins rolls up to 2 steps apart
    # (hand-checked: each roll's 4 nearest on the circle are +-1 and +-2)
    e4 = build_grasp_mdp(mug, k_orient=4).mdp.edges.numpy()
    a4 = e4[(e4 >= 1 + N).all(1)] - 1 - N
    i4, o4 = np.divmod(a4, O)
    assert np.all(i4[:, 0] == i4[:, 1]) and len(a4) == 2 * N * O
    assert set(((o4[:, 1] - o4[:, 0]) % O).tolist()) == {1, 2, O - 2, O - 1}
    with pytest.raises(ValueError, match="k_orient"):
        build_grasp_mdp(mug, k_orient=0)


def hand_scene():
    # R1(i) = -1 + 2 eig0_i ; R2(i, o) = -0.5 + 3 bit0(i, o)
    eig = np.zeros((4, 3))
    eig[:, 0] = [0.0, 1.0, 0.2, 0.9]
    bits = np.zeros((4, 2, 30), bool)
    bits[0, :, 0] = True
    bits[2, 0, 0] = True
    bits[3, 1, 0] = True
    return tiny_scene(eig=eig, bits=bits)


def linear_reward(mdp, theta_pairs):
    theta = np.zeros(mdp.num_features)
    for k, v in theta_pairs.items():
        theta[k] = v
    return mdp.features.numpy() @ theta


@pytest.mark.parametrize("planner", ["alpha_expansion", "greedy", "exact"])
def test_hand_checked_plan(planner):
    g = build_grasp_mdp(hand_scene(), k_points=1)
    r = linear_reward(g.mdp, {GATE1: -1.0, EIG[0]: 2.0, GATE2: -0.5, BITS[0]: 3.0})
    plan = make_planner(planner).plan(g.mdp, r, np.zeros(g.mdp.num_edges), horizon=3)
    # V2(i, o) = max(R2, 0); Q1 = R1 + V2; Q0(j) = max(0, max_o Q1(j, o)) = [1.5, 1, 1.9, 3.3]
    np.testing.assert_allclose(g.q0(plan.values.numpy()), [1.5, 1.0, 1.9, 3.3])
    assert g.greedy_grasp(plan.policy.numpy()) == (3, 1)
    pol = plan.policy.numpy()
    assert pol[2, g.point_roll_state(1, 0)] == g.RESTART  # R2 = -0.5 < 0: restart
    assert pol[1, g.point_state(2)] == 0  # roll 0 collides usefully (bit0 = 1)


def test_restart_everywhere_is_no_grasp():
    g = build_grasp_mdp(hand_scene(), k_points=1)
    r = linear_reward(g.mdp, {GATE1: 1.0, GATE2: -1.0})
    plan = make_planner("alpha_expansion").plan(g.mdp, r, np.zeros(g.mdp.num_edges), horizon=3)
    assert g.greedy_grasp(plan.policy.numpy()) is None
    np.testing.assert_allclose(g.q0(plan.values.numpy()), 1.0)  # R1 then restart at t = 2


def test_edges_change_the_hand_plan():
    # a strong edge weight makes the two rolls of a point agree (close both) at t = 2
    g = build_grasp_mdp(hand_scene(), k_points=1)
    r = linear_reward(g.mdp, {GATE1: -1.0, EIG[0]: 2.0, GATE2: -0.5, BITS[0]: 3.0})
    w = np.zeros(g.mdp.num_edges)
    e = g.mdp.edges.numpy()
    w[(e >= 5).all(1)] = 10.0  # roll edges only
    pol = make_planner("alpha_expansion").plan(g.mdp, r, w, horizon=3).policy.numpy()
    # point 2: close(o=0) +2.5, restart(o=1) 0 -> agree on close (2.5 - 0.5 + 10) vs restart (10)
    assert pol[2, g.point_roll_state(2, 1)] == g.CLOSE
    assert pol[2, g.point_roll_state(1, 0)] == g.RESTART  # point 1: both -0.5: restart both


def forward_return(mdp, policy, reward, H=3):
    """Return of a deterministic policy from s0 by simulating H steps (no shortcuts)."""
    s, total = 0, 0.0
    for _ in range(H):
        p = int(mdp.pair_index([s], [int(policy[s])])[0])
        total += reward[p]
        s = int(mdp.trans_next[mdp.trans_pair == p][0])
    return total


def test_one_state_likelihood_equals_brute_force(rng):
    pts = rng.normal(size=(3, 3)) * 0.01
    bits = rng.random((3, 3, 30)) < 0.4
    g = build_grasp_mdp(
        tiny_scene(points=pts, eig=rng.random((3, 3)), bits=bits, n_orient=3), k_points=1
    )
    mdp = g.mdp
    reward = rng.normal(size=mdp.num_pairs)
    w = rng.random(mdp.num_edges)
    demo = grasp_demonstrations(g, [(1, 2)])[0]
    e = mdp.edges.numpy()

    def score(pol):
        return forward_return(mdp, pol, reward) + w[pol[e[:, 0]] == pol[e[:, 1]]].sum()

    pols = [demo.policy]
    ptr = mdp.state_ptr.numpy()
    for s in demo.states:
        for p in range(ptr[s], ptr[s + 1]):
            a = int(mdp.pair_action[p])
            if a != demo.policy[s]:
                q = demo.policy.copy()
                q[s] = a
                pols.append(q)
    scores = np.array([score(q) for q in pols])
    brute = scores[0] - np.log(np.exp(scores - scores.max()).sum()) - scores.max()
    hood = PolicyNeighbourhood(mdp, demo.policy, "one_state", states=demo.states)
    got = float(hood(torch.as_tensor(reward), torch.as_tensor(w)))
    assert hood.num_deviations == len(pols) - 1 == 2 + 3 + 1
    assert got == pytest.approx(brute, abs=1e-10)


def test_demonstrations_one_per_trajectory(mug):
    g = build_grasp_mdp(mug)
    grasps = select_demo_grasps(mug, 6, np.random.default_rng(0))
    assert len({i for i, _ in grasps}) == 6 and all(mug.success[i, o] for i, o in grasps)
    demos = grasp_demonstrations(g, grasps)
    assert len(demos) == 6
    for (i, o), d in zip(grasps, demos, strict=False):
        np.testing.assert_array_equal(
            d.states, [g.s0, g.point_state(i), int(g.point_roll_state(i, o))]
        )
        assert d.policy[g.s0] == i and d.policy[g.point_state(i)] == o
        assert d.policy[g.point_roll_state(i, o)] == g.CLOSE
    assert select_demo_grasps(mug, 6, np.random.default_rng(0)) == grasps  # seeded


def test_seeded_scene_and_mdp_reproducible():
    a = build_grasp_mdp(make_scene("pot", np.random.default_rng(5), n_points=50)).mdp
    b = build_grasp_mdp(make_scene("pot", np.random.default_rng(5), n_points=50)).mdp
    assert torch.equal(a.features, b.features) and torch.equal(a.edges, b.edges)


def test_bad_inputs():
    with pytest.raises(ValueError, match="empty"):
        build_grasp_mdp(
            tiny_scene(points=np.zeros((0, 3)), eig=np.zeros((0, 3)), bits=np.zeros((0, 2, 30)))
        )
    pts = np.array([[0.0, 0, 0], [np.nan, 0, 0], [0.03, 0, 0], [0.04, 0, 0]])
    with pytest.raises(ValueError, match="point 1 is not finite"):
        build_grasp_mdp(tiny_scene(points=pts), k_points=1)
    with pytest.raises(ValueError, match="more than k_points"):
        build_grasp_mdp(tiny_scene())  # 4 points, k = 6
    with pytest.raises(ValueError, match=r"collision: expected shape \(4, 2, 30\)"):
        build_grasp_mdp(tiny_scene(bits=np.zeros((4, 3, 30))), k_points=1)
    g = build_grasp_mdp(tiny_scene(), k_points=1)
    with pytest.raises(ValueError, match="point 7 does not exist"):
        grasp_demonstrations(g, [(0, 0), (7, 1)])
    with pytest.raises(ValueError, match="roll 2 does not exist"):
        grasp_demonstrations(g, [(0, 2)])
    with pytest.raises(ValueError, match="no ground-truth"):
        select_demo_grasps(tiny_scene(), 1, np.random.default_rng(0))
    with pytest.raises(ValueError, match="eig_transform"):
        build_grasp_mdp(tiny_scene(), k_points=1, eig_transform=(np.zeros(3), np.zeros(3)))


def test_empty_cloud_from_the_scene_layer_end_to_end():
    # the scene layer refuses a view that sees nothing; the error names the cause
    with pytest.raises(ValueError):
        make_scene("mug", np.random.default_rng(0), n_points=0)


def test_label_mdp(mug):
    lab = build_label_mdp(mug)
    m = lab.mdp
    assert (
        m.num_states == mug.n_points and m.horizon == 1 and float(m.initial.sum()) == mug.n_points
    )
    f = m.features.numpy()
    grasp = m.pair_action.numpy() == lab.GRASP
    assert np.all(f[grasp, GATE1] == 1) and np.all(f[~grasp] == 0)
    np.testing.assert_array_equal(f[grasp][:, EIG], mug.eigenvalues)
    assert m.layers().max() == 0
