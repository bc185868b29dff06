"""The L-BFGS learner: recovery, separability, the prior, methods and demonstrations."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import torch
from scipy.special import logsumexp
from tabular import all_policies, brute_score, layered_tabular, random_tabular

from salnet import StructuredMDP
from salnet.learning import Demonstration, learn, separating_direction
from salnet.model.graphs import grid_edges
from salnet.model.kernels import LinearReward
from salnet.model.likelihood import PolicyNeighbourhood


def small_grid(H=6, W=9, slip=0.05):
    """A gridworld with a bad block and a goal (independent of salnet.envs)."""
    S = H * W
    bad = np.zeros((H, W), bool)
    bad[1:4, 3:5] = True
    bad[3:6, 6] = True
    goal = np.zeros((H, W), bool)
    goal[0, W - 1] = True
    moves = [(-1, 0), (1, 0), (0, 1), (0, -1)]
    T = np.zeros((S, 4, S))
    for r in range(H):
        for c in range(W):
            nxt = [min(max(r + dr, 0), H - 1) * W + min(max(c + dc, 0), W - 1) for dr, dc in moves]
            for a in range(4):
                T[r * W + c, a, nxt[a]] += 1 - slip
                for b in range(4):
                    T[r * W + c, a, nxt[b]] += slip / 4
    phi = np.stack([goal.ravel(), bad.ravel()], 1).astype(float)[:, None, :].repeat(4, 1)
    return T, phi, grid_edges(H, W)


def optimal_policy(T, reward, gamma):
    Q = np.zeros(reward.shape)
    for _ in range(5000):
        Q_new = reward + gamma * T @ Q.max(1)
        if np.abs(Q_new - Q).max() < 1e-12:
            break
        Q = Q_new
    return Q.argmax(1)


@pytest.fixture(scope="module")
def grid():
    T, phi, edges = small_grid()
    S = T.shape[0]
    expert = optimal_policy(T, phi @ np.array([1.0, -20.0]), 0.95)
    mdp = StructuredMDP(T, phi, edges, np.ones(S), 0.95, initial_scale=S)
    return T, phi, mdp, expert


@pytest.mark.parametrize("method", ["sal", "maxent"])
def test_recovery_on_a_small_gridworld(grid, method):
    """With a weak prior both methods recover the expert (>= 95 % of states).

    The expert is exactly optimal for the features, so the prior decides the learned bad/goal
    ratio; a strong prior (l2 >= 0.01 on this map) shrinks it and MaxEnt then recovers only ~89 %.
    """
    T, phi, mdp, expert = grid
    model = learn(mdp, Demonstration.full(mdp, expert), method=method, l2=1e-5)
    assert model.result.converged
    theta = model.theta.detach().numpy()
    learned = optimal_policy(T, phi @ theta, 0.95)
    assert np.mean(learned == expert) >= 0.95
    assert theta[1] < 0 < theta[0]


def test_separability_is_detected_and_the_prior_bounds_the_weights(grid, caplog):
    _, _, mdp, expert = grid
    demo = Demonstration.full(mdp, expert)
    with caplog.at_level(logging.WARNING):
        weak = learn(mdp, demo, method="maxent", l2=1e-3)
        free = learn(mdp, demo, method="maxent", l2=0.0, max_iter=300)
    assert weak.separable and free.separable
    assert "do not exist" in caplog.text and "l2 = 0" in caplog.text
    strong = learn(mdp, demo, method="maxent", l2=1.0)
    norms = [float(m.theta.detach().norm()) for m in (strong, weak, free)]
    assert norms[0] < norms[1] < norms[2]  # weaker prior, larger weights; none -> unbounded growth


def test_separating_direction_is_a_real_direction_of_ascent():
    # Not separable by construction: one state whose expert action has features (0, 0) strictly
    # inside the hull of the alternatives' (+-1, 0), (0, +-1): every direction makes some
    # deviation more likely, so the MLE exists (theta = 0 by symmetry).
    phi = np.array([[[0.0, 0.0], [1, 0], [-1, 0], [0, 1], [0, -1]]])
    mdp = StructuredMDP(np.ones((1, 5, 1)), phi, np.zeros((0, 2), int), [1.0], 0.5)
    model = learn(mdp, Demonstration.full(mdp, [0]), l2=0.0, tol_grad=1e-10)
    assert model.separable is False and model.result.converged
    np.testing.assert_allclose(model.theta.numpy(), 0, atol=1e-6)
    # separable by construction: deviation scores G x with G = -I
    G = -torch.eye(3, dtype=torch.float64)
    x = separating_direction(lambda v: G @ v, 3)
    assert x is not None and np.all(G.numpy() @ x <= 1e-9) and np.any(G.numpy() @ x < -1e-6)
    assert separating_direction(lambda v: torch.cat([G @ v, -G @ v]), 3) is None


def test_separability_is_unknown_when_the_check_is_skipped(grid, caplog):
    _, _, mdp, expert = grid
    with caplog.at_level(logging.WARNING):
        model = learn(mdp, Demonstration.full(mdp, expert), check_separable=False)
    assert model.separable is None and model.summary()["separable"] is None


def test_logistic_regression_optimum_satisfies_its_own_stationarity(rng):
    """method='logreg' with policy_set='all': gradient of the independent softmax likelihood."""
    S, A, K, l2 = 6, 3, 2, 0.1
    T, phi, edges, mu0 = random_tabular(rng, S, A, K)
    mdp = StructuredMDP(T, phi, edges, mu0, 0.9)
    pi = rng.integers(0, A, size=S)
    theta = (
        learn(
            mdp,
            Demonstration.full(mdp, pi),
            method="logreg",
            policy_set="all",
            l2=l2,
            learning_start="env",
        )
        .theta.detach()
        .numpy()
    )
    logits = mu0[:, None] * (phi @ theta)
    p = np.exp(logits - logits.max(1, keepdims=True))
    p /= p.sum(1, keepdims=True)
    x = mu0[:, None, None] * phi
    grad = sum(x[s, pi[s]] - p[s] @ x[s] for s in range(S)) - l2 * theta
    np.testing.assert_allclose(grad, 0, atol=1e-6)


def test_representer_linear_kernel_equals_primal(rng):
    T, phi, edges, mu0 = random_tabular(rng, 5, 3, 2)
    mdp = StructuredMDP(T, phi, edges, mu0, 0.9)
    demo = Demonstration.full(mdp, rng.integers(0, 3, size=5))
    primal = learn(mdp, demo, l2=0.5, tol_grad=1e-10)
    dual = learn(mdp, demo, l2=0.5, representer=True, tol_grad=1e-10)
    np.testing.assert_allclose(
        dual.theta.detach().numpy(), primal.theta.detach().numpy(), atol=1e-6
    )
    np.testing.assert_allclose(dual.lam.detach().numpy(), primal.lam.detach().numpy(), atol=1e-6)


def _np_kernel(kind, x, y):
    if kind == "quadratic":
        return (x @ y.T + 1.0) ** 2
    if kind == "rbf":
        return np.exp(-((x[:, None] - y[None]) ** 2).sum(-1) / 2.0)
    return (x[:, None] == y[None]).sum(-1).astype(float)  # hamming: agreeing coordinates


def _brute_nll(T, phi, edges, mu0, gamma, pi, reward_table, lam, policy_set):
    """-log P(pi) by re-solving every policy of the set (numpy), reward given per (s, a)."""
    S, A = reward_table.shape
    score = lambda p: brute_score(T, reward_table[..., None], edges, mu0, gamma, [1.0], lam, p)
    if policy_set == "all":
        members = all_policies(S, A)
    else:
        members = [pi]
        for s in range(S):
            for a in range(A):
                if a != pi[s]:
                    q = pi.copy()
                    q[s] = a
                    members.append(q)
    return -(score(pi) - logsumexp([score(p) for p in members]))


def _fd_grad(f, x, h=1e-6):
    return np.array([(f(x + h * e) - f(x - h * e)) / (2 * h) for e in np.eye(len(x))])


@pytest.mark.parametrize("policy_set", ["one_state", "all"])
def test_sal_optimum_is_stationary_for_the_brute_force_posterior(rng, policy_set):
    """At the learned (theta, lambda), the gradient of an independently computed Eq. 3 negative
    log-posterior (every policy of the set re-solved in numpy) vanishes."""
    S, A, K, gamma, l2 = 4, 2, 2, 0.8, 0.3
    T, phi, edges, mu0 = random_tabular(rng, S, A, K)
    mdp = StructuredMDP(T, phi, edges, mu0, gamma)
    pi = rng.integers(0, A, size=S)
    model = learn(
        mdp,
        Demonstration.full(mdp, pi),
        policy_set=policy_set,
        l2=l2,
        tol_grad=1e-10,
        learning_start="env",  # the brute force below uses the MDP's own mu0
    )
    x = np.concatenate([model.theta.numpy(), model.lam.numpy()])

    def posterior(v):
        return (
            _brute_nll(T, phi, edges, mu0, gamma, pi, phi @ v[:K], v[K:], policy_set)
            + 0.5 * l2 * v @ v
        )

    np.testing.assert_allclose(_fd_grad(posterior, x), 0, atol=1e-5)


def test_default_learning_start_is_one_per_demonstrated_choice_state(rng):
    """learning_start='auto' on a discounted MDP: the optimum is stationary for the brute-force
    posterior with mu0 = 1 on every state with a real choice (state 3 has two equivalent
    actions, so mu0(3) = 0), not under the MDP's own mu0; the model keeps that mu0."""
    S, A, K, gamma, l2 = 5, 2, 2, 0.8, 0.3
    T, phi, edges, mu0 = random_tabular(rng, S, A, K)
    T[3, 1], phi[3, 1] = T[3, 0], phi[3, 0]  # state 3: both actions equivalent
    mdp = StructuredMDP(T, phi, edges, mu0, gamma)
    pi = rng.integers(0, A, size=S)
    model = learn(mdp, Demonstration.full(mdp, pi), l2=l2, tol_grad=1e-10)
    start = np.array([1.0, 1.0, 1.0, 0.0, 1.0])
    np.testing.assert_array_equal(model.learning_start.numpy(), start)
    x = np.concatenate([model.theta.numpy(), model.lam.numpy()])

    def posterior(v, m0):
        nll = _brute_nll(T, phi, edges, m0, gamma, pi, phi @ v[:K], v[K:], "one_state")
        return nll + 0.5 * l2 * v @ v

    np.testing.assert_allclose(_fd_grad(lambda v: posterior(v, start), x), 0, atol=1e-5)
    assert np.abs(_fd_grad(lambda v: posterior(v, mu0), x)).max() > 1e-3  # not the env's mu0
    env = learn(mdp, Demonstration.full(mdp, pi), l2=l2, learning_start="env")
    np.testing.assert_allclose(env.learning_start.numpy(), mu0)
    with pytest.raises(ValueError, match="learning_start: expected one of 'auto'"):
        learn(mdp, Demonstration.full(mdp, pi), learning_start="start")
    with pytest.raises(ValueError, match=r"learning_start: expected shape \(5,\)"):
        learn(mdp, Demonstration.full(mdp, pi), learning_start=np.ones(4))
    with pytest.raises(ValueError, match="learning_start: expected finite masses"):
        learn(mdp, Demonstration.full(mdp, pi), learning_start=np.array([1, -1, 0, 0, 0.0]))


@pytest.mark.parametrize("kernel", ["quadratic", "rbf", "hamming"])
def test_kernel_reward_optimum_is_stationary_for_the_brute_force_posterior(rng, kernel):
    """Representer weights alpha: gradient of the numpy posterior with R = K(phi, support) alpha
    and prior l2/2 alpha^T K_ss alpha vanishes at the learned alpha."""
    S, A, K, gamma, l2 = 4, 2, 3, 0.8, 0.2
    T, phi, edges, mu0 = random_tabular(rng, S, A, K)
    phi = (phi > 0).astype(float) if kernel == "hamming" else phi
    mdp = StructuredMDP(T, phi, edges, mu0, gamma)
    pi = rng.integers(0, A, size=S)
    model = learn(
        mdp,
        Demonstration.full(mdp, pi),
        method="maxent",
        reward_kernel=kernel,
        l2=l2,
        tol_grad=1e-10,
        learning_start="env",
    )
    support = model.reward.support.numpy()
    Kx = _np_kernel(kernel, phi.reshape(S * A, K), support)
    Kss = _np_kernel(kernel, support, support)
    alpha = model.reward.weights.detach().numpy()

    def posterior(a):
        table = (Kx @ a).reshape(S, A)
        return (
            _brute_nll(T, phi, np.zeros((0, 2), int), mu0, gamma, pi, table, [0.0], "one_state")
            + 0.5 * l2 * a @ Kss @ a
        )

    np.testing.assert_allclose(_fd_grad(posterior, alpha), 0, atol=1e-5)
    with pytest.raises(ValueError, match="primal weights exist for the linear kernel only"):
        _ = model.theta


def test_fixed_goal_weight(grid):
    _, _, mdp, expert = grid
    model = learn(mdp, Demonstration.full(mdp, expert), fixed_reward={0: 1.0}, l2=1e-2)
    assert float(model.theta[0]) == 1.0 and float(model.theta[1]) < 0


def test_amn_and_logreg_ignore_future_rewards(grid):
    _, _, mdp, expert = grid
    demo = Demonstration.full(mdp, expert)
    amn = learn(mdp, demo, method="amn")
    assert amn.edge is not None and float(amn.lam[0]) > 0
    # action-independent features carry no information when gamma = 0: theta stays 0
    np.testing.assert_allclose(
        learn(mdp, demo, method="logreg").theta.detach().numpy(), 0, atol=1e-8
    )


def test_learn_validates_its_arguments(grid):
    _, _, mdp, expert = grid
    demo = Demonstration.full(mdp, expert)
    for kwargs, match in [
        ({"method": "gail"}, "method"),
        ({"reward_kernel": "cosine"}, "reward_kernel"),
        ({"policy_set": "every"}, "policy_set"),
        ({"l2": -1.0}, "l2"),
        ({"l2": float("nan")}, "l2"),
        ({"reward_kernel": "rbf", "fixed_reward": {0: 1.0}}, "fixed_reward"),
    ]:
        with pytest.raises(ValueError, match=match):
            learn(mdp, demo, **kwargs)
    with pytest.raises(ValueError, match="demonstrations"):
        learn(mdp, [])


def test_trajectory_demonstrations_and_completion():
    # a path 0 - 1 - 2 - 3 - 4; demonstrated: state 1 plays 1, state 4 plays 0
    S, A = 5, 2
    T = np.full((S, A, S), 1 / S)
    mask = np.ones((S, A), bool)
    mask[3, 0] = False  # state 3 cannot play 0: falls back to its first valid action (1)
    mdp = StructuredMDP(
        T,
        np.zeros((S, A, 1)),
        [[i, i + 1] for i in range(S - 1)],
        np.ones(S) / S,
        0.5,
        action_mask=mask,
    )
    demo = Demonstration.from_trajectories(mdp, [[(1, 1), (4, 0)]])
    np.testing.assert_array_equal(demo.states, [1, 4])
    np.testing.assert_array_equal(demo.policy, [1, 1, 1, 1, 0])
    first = Demonstration.from_trajectories(mdp, [np.array([[1, 1], [4, 0]])], completion="first")
    np.testing.assert_array_equal(first.policy, [0, 1, 0, 1, 0])
    with pytest.raises(ValueError, match=r"state 1 is demonstrated with actions \[0, 1\]"):
        Demonstration.from_trajectories(mdp, [[(1, 1)], [(1, 0)]], reduce="unanimous")
    with pytest.raises(ValueError, match="not a valid action of state 3"):
        Demonstration.from_trajectories(mdp, [[(3, 0)]])
    with pytest.raises(ValueError, match=r"\(T, 2\)"):
        Demonstration.from_trajectories(mdp, [[1, 2, 3]])
    with pytest.raises(ValueError, match="completion"):
        Demonstration.from_trajectories(mdp, [[(1, 1)]], completion="greedy")
    # deviations only at S^E: 2 states x 1 alternative action
    model = learn(mdp, demo, l2=1.0)
    assert model.result is not None


def test_summary_writer_receives_scalars(grid, tmp_path):
    from torch.utils.tensorboard import SummaryWriter

    _, _, mdp, expert = grid
    with SummaryWriter(tmp_path) as w:
        learn(mdp, Demonstration.full(mdp, expert), writer=w, max_iter=3)
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(tmp_path))
    acc.Reload()
    assert {"train/objective", "train/grad_norm", "train/theta_0", "train/lambda_0"} <= set(
        acc.Tags()["scalars"]
    )


# --------------------------------------------------------------------------- fixed-design fast path
def _layered(rng):
    T, phi, edges, mu0, mask = layered_tabular(rng)
    mdp = StructuredMDP(T, phi, edges, mu0, 1.0, action_mask=mask, horizon=3)
    return mdp, [np.array([1, 0, 2, 1, 0, 1, 1, 0])]


def _tabular(rng, S=6, A=3, gamma=0.9, demos=2):
    T, phi, edges, mu0 = random_tabular(rng, S, A, 2)
    mdp = StructuredMDP(T, phi, edges, mu0, gamma)
    return mdp, [rng.integers(0, A, size=S) for _ in range(demos)]


FAST_CASES = {
    "sal_one_state_fixed_coordinate": (_tabular, {"fixed_reward": {1: -0.7}}),
    "sal_all": (_tabular, {"policy_set": "all"}),
    "sal_sampled": (_tabular, {"policy_set": "sampled", "num_samples": 40, "deviations": 2}),
    "maxent_quadratic_kernel": (_tabular, {"method": "maxent", "reward_kernel": "quadratic"}),
    "sal_rbf_edge_kernel": (_tabular, {"reward_kernel": "rbf", "edge_kernel": "rbf"}),
    "amn": (_tabular, {"method": "amn"}),
    "layered": (_layered, {}),
}


@pytest.mark.parametrize("case", sorted(FAST_CASES))
def test_fixed_design_objective_and_gradient_equal_the_autograd_path(rng, case):
    """The closed-form objective/gradient against autograd through PolicyNeighbourhood."""
    from salnet.learning.design import FixedDesign, model_prior

    build, kwargs = FAST_CASES[case]
    mdp, policies = build(rng)
    l2 = 0.3
    demos = [Demonstration.full(mdp, p) for p in policies]
    model = learn(
        mdp, demos, l2=l2, max_iter=1, check_separable=False, fixed_design=False, **kwargs
    )
    from salnet.learning.sal import METHODS, with_discount

    train_mdp = with_discount(mdp, 0.0) if METHODS[model.method].myopic else mdp
    hoods = [
        PolicyNeighbourhood(
            train_mdp,
            d.policy,
            kwargs.get("policy_set", "one_state"),
            num_samples=kwargs.get("num_samples", 256),
            deviations=kwargs.get("deviations", 1),
            generator=torch.Generator().manual_seed(0),
        )
        for d in demos
    ]
    params = [p for p in model.parameters() if p.requires_grad]

    def parts():
        return model.reward_of(mdp), model.edge_weights_of(mdp)

    def coefficients():
        lin = isinstance(model.reward, LinearReward)
        return (
            model.reward.theta if lin else model.reward.weights,
            model.edge.weights if model.edge is not None else None,
        )

    designs = (
        model.reward.design_matrix(mdp.features).detach(),
        model.edge.design_matrix(mdp.edge_features).detach()
        if model.edge is not None
        else torch.zeros(mdp.num_edges, 0, dtype=torch.float64),
    )
    design = FixedDesign.build(
        params, hoods, coefficients, designs, lambda: model_prior(model.reward, model.edge)
    )
    assert design is not None
    fun = design.objective(l2)
    sizes = [p.numel() for p in params]
    for _ in range(3):
        x = rng.normal(size=sum(sizes))
        for p, chunk in zip(params, np.split(x, np.cumsum(sizes)[:-1]), strict=False):
            p.data.copy_(torch.tensor(chunk).reshape(p.shape))
            p.grad = None
        r, w = parts()
        loss = -sum(h(r, w) for h in hoods) + 0.5 * l2 * model_prior(model.reward, model.edge)
        loss.backward()
        grad = torch.cat([p.grad.reshape(-1) for p in params]).numpy()
        f, g = fun(x)
        assert f == pytest.approx(float(loss.detach()), rel=1e-12, abs=1e-12)
        np.testing.assert_allclose(g, grad, rtol=1e-9, atol=1e-11)


@pytest.mark.parametrize("case", sorted(FAST_CASES))
def test_fixed_design_and_autograd_learn_the_same_weights(rng, case):
    build, kwargs = FAST_CASES[case]
    mdp, policies = build(rng)
    demos = [Demonstration.full(mdp, p) for p in policies]
    fast = learn(mdp, demos, l2=0.3, tol_grad=1e-9, tol_change=0.0, fixed_design=True, **kwargs)
    slow = learn(mdp, demos, l2=0.3, tol_grad=1e-9, tol_change=0.0, fixed_design=False, **kwargs)
    assert fast.result.converged and slow.result.converged
    assert fast.result.objective == pytest.approx(slow.result.objective, rel=1e-10)
    assert fast.separable == slow.separable
    # the learned functions (parameters may differ along near-flat directions of a kernel's Gram)
    np.testing.assert_allclose(
        fast.reward_of(mdp).detach(), slow.reward_of(mdp).detach(), atol=1e-7
    )
    np.testing.assert_allclose(
        fast.edge_weights_of(mdp).detach(), slow.edge_weights_of(mdp).detach(), atol=1e-7
    )
    if kwargs.get("reward_kernel", "linear") == "linear":
        np.testing.assert_allclose(fast.theta, slow.theta, atol=1e-7)


class _ExpReward(torch.nn.Module):
    """R = phi . exp(v): not affine in its parameter v (a plain module, autograd path)."""

    def __init__(self, k):
        super().__init__()
        self.v = torch.nn.Parameter(torch.zeros(k, dtype=torch.float64))

    def forward(self, x):
        return x @ torch.exp(self.v)


def test_a_model_not_affine_in_its_parameters_uses_autograd(rng):
    mdp, policies = _tabular(rng, demos=1)
    demo = Demonstration.full(mdp, policies[0])
    with pytest.raises(
        ValueError, match=r"fixed_design=True: \['reward_model \(_ExpReward\)'\] not declared"
    ):
        learn(mdp, demo, reward_model=_ExpReward(2), fixed_design=True)
    model = learn(
        mdp,
        demo,
        reward_model=_ExpReward(2),
        l2=0.3,
        tol_grad=1e-10,
        check_separable=False,
        learning_start="env",
    )
    v = model.reward.v.detach().numpy()
    h = PolicyNeighbourhood(mdp, policies[0])

    def post(u):
        r = mdp.features @ torch.tensor(np.exp(u))
        return float(-h(r, model.edge_weights_of(mdp).detach()) + 0.15 * (u @ u)) + 0.15 * float(
            model.lam @ model.lam
        )

    np.testing.assert_allclose(_fd_grad(post, v), 0, atol=1e-5)


def test_sparse_and_dense_one_state_paths_learn_the_same_weights():
    """A 20x20 gridworld (400 states): the sparse path (selected inversion, no dense M) and the
    dense inverse give the same objective and weights."""
    from salnet.envs import gridworld as gw

    layout = gw.random_layout(20, 20, np.random.default_rng(3))
    mdp = gw.make_gridworld_mdp(layout)
    demo = Demonstration.full(mdp, gw.expert_policy(layout))
    kw = {"l2": 1e-2, "tol_grad": 1e-9, "tol_change": 0.0, "check_separable": False}
    sparse = learn(mdp, demo, dense_limit=0, **kw)
    dense = learn(mdp, demo, dense_limit=10**6, **kw)
    assert sparse.result.objective == pytest.approx(dense.result.objective, rel=1e-11)
    np.testing.assert_allclose(sparse.theta, dense.theta, rtol=1e-7)
    np.testing.assert_allclose(sparse.lam, dense.lam, rtol=1e-7)


def test_fixed_design_polishes_to_the_optimum_at_float64_precision(grid):
    """Newton polish: the autograd gradient (independent of the design) vanishes at the
    learned weights far below L-BFGS's tol_grad."""
    _, _, mdp, expert = grid
    model = learn(
        mdp, Demonstration.full(mdp, expert), l2=1e-2, fixed_reward={0: 1.0}, check_separable=False
    )
    assert model.result.grad_norm < 1e-12
    theta = model.theta.clone().requires_grad_(True)
    lam = model.lam.clone().requires_grad_(True)
    hood = PolicyNeighbourhood(mdp, expert)
    loss = -hood(mdp.features @ theta, mdp.edge_features @ lam) + 0.5e-2 * (
        theta[1] ** 2 + lam @ lam
    )
    g_theta, g_lam = torch.autograd.grad(loss, (theta, lam))
    assert abs(float(g_theta[1])) < 1e-11 and float(g_lam.abs().max()) < 1e-11
