"""Any nn.Module as reward / edge model (deep SAL): contract, exact gradients, restarts,
several MDPs, held-out selection, deep MaxEnt IRL."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

import salnet
from salnet.learning import Demonstration, learn, learn_mce_irl
from salnet.learning.modules import regularizer, reinitialize
from salnet.model import StructuredMDP
from salnet.model.kernels import AffineModel, LinearReward
from salnet.model.likelihood import PolicyNeighbourhood
from salnet.model.nets import FCNReward, MLPReward
from tests.tabular import random_tabular


def _tabular(seed=0, S=6, A=3, K=3, gamma=0.9):
    rng = np.random.default_rng(seed)
    T, phi, edges, _ = random_tabular(rng, S, A, K)
    # mu0 = 1 per state: learn()'s default learning start for a full demonstration, so the
    # neighbourhoods below (built on this MDP) are the ones learn() fitted
    mdp = StructuredMDP(T, phi, edges, np.ones(S), gamma, initial_scale=S)
    return mdp, Demonstration.full(mdp, rng.integers(0, A, size=S))


class _Masquerade(nn.Module):
    """The issue's MLP made to look like a kernel: hidden layer as design_matrix, output layer
    as weights. Not an AffineModel, so it must train through its forward."""

    def __init__(self, k, h=5):
        super().__init__()
        self.hidden = nn.Linear(k, h, dtype=torch.float64)
        self.weights = nn.Parameter(torch.full((h,), 0.1, dtype=torch.float64))

    def design_matrix(self, x):
        return torch.tanh(self.hidden(x))

    def squared_norm(self):
        return self.weights.pow(2).sum()

    def forward(self, x):
        return self.design_matrix(x) @ self.weights


class _LyingAffine(AffineModel):
    """Declares affinity but its design depends on parameters: must be refused."""

    def __init__(self, k, h=4):
        super().__init__()
        self.hidden = nn.Linear(k, h, dtype=torch.float64)
        self.weights = nn.Parameter(torch.zeros(h, dtype=torch.float64))

    def design_matrix(self, x):
        return torch.tanh(self.hidden(x))

    def squared_norm(self):
        return self.weights.pow(2).sum()


class _Recording:
    """A neighbourhood that records the (reward, edge weights) the optimiser evaluates."""

    def __init__(self, hood):
        self.hood, self.seen = hood, []

    def __call__(self, r, w):
        self.seen.append((r.detach().clone(), w.detach().clone()))
        return self.hood(r, w)

    def deviation_scores(self, r, w):
        return self.hood.deviation_scores(r, w)

    @property
    def num_deviations(self):
        return self.hood.num_deviations


# ---------------------------------------------------------------------------- contract
def test_nets_map_features_to_one_value_per_row():
    x = torch.randn(7, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    net = MLPReward(3, hidden=(4, 4))
    assert net(x).shape == (7,) and net(x[None]).shape == (1, 7)
    with pytest.raises(ValueError, match=r"features: expected shape \(\.\.\., 3\), got \(7, 2\)"):
        net(x[:, :2])
    with pytest.raises(ValueError, match="hidden"):
        MLPReward(3, hidden=0)
    with pytest.raises(ValueError, match="activation"):
        MLPReward(3, activation="sigmoidal")
    # same seed, same parameters; drawn without touching the global RNG
    state = torch.random.get_rng_state()
    a, b = MLPReward(3, seed=5), MLPReward(3, seed=5)
    assert torch.equal(torch.random.get_rng_state(), state)
    for p, q in zip(a.parameters(), b.parameters(), strict=False):
        assert torch.equal(p, q)
    fcn = FCNReward(2, 4, 5, hidden=(6,))  # 4 cells wide, 5 actions, any height
    y = torch.randn(3 * 4 * 5, 2, dtype=torch.float64)
    assert fcn(y).shape == (60,) and fcn(torch.stack([y, y])).shape == (2, 60)
    assert fcn(torch.cat([y, y])).shape == (120,)  # a taller grid, the same parameters
    with pytest.raises(ValueError, match=r"expected shape \(\.\.\., H \* 20, 2\)"):
        fcn(y[:10])
    with pytest.raises(ValueError, match=r"expected shape \(\.\.\., 3 \* 20, 2\)"):
        FCNReward(2, 4, 5, height=3)(torch.cat([y, y]))


def test_fcn_is_translation_equivariant():
    """Fully convolutional: shifting the feature map shifts the reward (away from borders)."""
    H, W, A, K = 6, 6, 1, 2
    fcn = FCNReward(K, W, A, hidden=(4,), kernel_size=3, seed=1)
    g = torch.zeros(H, W, K, dtype=torch.float64)
    g[2, 2] = torch.tensor([1.0, -0.5], dtype=torch.float64)
    shifted = torch.roll(g, shifts=(1, 1), dims=(0, 1))
    r = fcn(g.reshape(-1, K)).reshape(H, W).detach()
    r2 = fcn(shifted.reshape(-1, K)).reshape(H, W).detach()
    torch.testing.assert_close(r2[2:5, 2:5], r[1:4, 1:4], rtol=0, atol=1e-12)


def test_a_plain_module_is_refused_from_the_fixed_design_path_and_trains_by_autograd():
    mdp, demo = _tabular()
    with pytest.raises(ValueError, match=r"fixed_design=True: \['reward_model \(_Masquerade\)'\]"):
        learn(mdp, demo, reward_model=_Masquerade(3), fixed_design=True)
    net = _Masquerade(3)
    hidden0 = net.hidden.weight.detach().clone()
    model = learn(mdp, demo, reward_model=net, l2=0.1, check_separable=False)
    assert model.reward is net and model.separable is None and model.result.converged
    # the hidden layer was trained by the likelihood, not frozen and shrunk by the prior alone
    moved = float((net.hidden.weight.detach() - hidden0).abs().max())
    assert moved > 1e-3 and float(net.hidden.weight.detach().abs().max()) > 1e-2
    # at the optimum: the full-parameter gradient of objective vanishes
    hood = PolicyNeighbourhood(mdp, demo.policy)
    params = [p for p in model.parameters() if p.requires_grad]
    loss = -hood(model.reward_of(mdp), model.edge_weights_of(mdp)) + 0.05 * sum(
        p.pow(2).sum() for p in params
    )
    grads = torch.autograd.grad(loss, params)
    assert max(float(g.abs().max()) for g in grads) < 1e-5


def test_a_module_declared_affine_whose_design_depends_on_parameters_is_refused():
    mdp, demo = _tabular()
    with pytest.raises(ValueError, match="design_matrix depends on the parameters"):
        learn(mdp, demo, reward_model=_LyingAffine(3))


def test_a_module_without_forward_or_with_a_wrong_output_shape_is_refused():
    mdp, demo = _tabular()

    class NoForward(nn.Module):
        def __init__(self):
            super().__init__()
            self.weights = nn.Parameter(torch.zeros(3, dtype=torch.float64))

        def design_matrix(self, x):
            return x

    with pytest.raises(ValueError, match="reward_model: NoForward has no forward"):
        learn(mdp, demo, reward_model=NoForward())
    with pytest.raises(TypeError, match="reward_model: expected a torch.nn.Module"):
        learn(mdp, demo, reward_model=lambda x: x.sum(-1))
    wide = nn.Linear(3, 2, dtype=torch.float64)
    with pytest.raises(ValueError, match=r"reward_model: Linear maps features \(18, 3\) to shape"):
        learn(mdp, demo, reward_model=wide, check_separable=False)
    # a trailing singleton (P, 1), as nn.Linear(K, 1) gives, is accepted
    model = learn(mdp, demo, reward_model=nn.Linear(3, 1), max_iter=5, check_separable=False)
    assert model.reward_of(mdp).shape == (mdp.num_pairs,)
    assert model.reward.weight.dtype == torch.float64  # trained in float64
    with pytest.raises(ValueError, match="edge_model: method='maxent' has no structure term"):
        learn(mdp, demo, method="maxent", edge_model=MLPReward(1))
    with pytest.raises(ValueError, match="fixed_reward: applies to the primal linear reward"):
        learn(mdp, demo, reward_model=MLPReward(3), fixed_reward={0: 1.0})


def test_prior_is_l2_on_all_parameters_unless_the_module_has_a_regularizer():
    net = MLPReward(3, hidden=4)
    total = sum(float(p.detach().pow(2).sum()) for p in net.parameters())
    assert float(regularizer(net).detach()) == pytest.approx(total, rel=1e-14)

    class Own(MLPReward):
        def regularizer(self):
            return self.net[-1].weight.pow(2).sum()

    own = Own(3, hidden=4)
    assert float(regularizer(own).detach()) == pytest.approx(
        float(own.net[-1].weight.detach().pow(2).sum())
    )
    lin = LinearReward(3, fixed={0: 2.0})
    assert float(regularizer(lin).detach()) == float(lin.squared_norm().detach())


# ---------------------------------------------------------------------------- exactness
def test_likelihood_gradient_through_nonlinear_modules_matches_finite_differences():
    """gradcheck (float64) of Eq. 5's objective in the parameters of an MLP reward and an MLP
    edge model, through the one-state neighbourhood."""
    mdp, demo = _tabular(S=5, A=2, K=2)
    reward, edge = MLPReward(2, hidden=3, seed=1), MLPReward(1, hidden=2, seed=2)
    hood = PolicyNeighbourhood(mdp, demo.policy)
    names_r = [n for n, _ in reward.named_parameters()]
    names_e = [n for n, _ in edge.named_parameters()]
    flat = [p.detach().clone().requires_grad_(True) for p in reward.parameters()] + [
        p.detach().clone().requires_grad_(True) for p in edge.parameters()
    ]

    def objective(*ps):
        pr = dict(zip(names_r, ps[: len(names_r)], strict=False))
        pe = dict(zip(names_e, ps[len(names_r) :], strict=False))
        r = torch.func.functional_call(reward, pr, (mdp.features,))
        w = torch.func.functional_call(edge, pe, (mdp.edge_features,))
        return -hood(r, w) + 0.05 * sum(p.pow(2).sum() for p in ps)

    assert torch.autograd.gradcheck(objective, tuple(flat), eps=1e-6, atol=1e-7, rtol=1e-5)


def _objective_and_grad(hood, reward, edge, mdp, fast):
    params = [*reward.parameters(), *edge.parameters()]
    for p in params:
        p.grad = None
    r, w = reward(mdp.features), edge(mdp.edge_features)
    log_p = hood.log_prob(r, w) if fast else hood(r, w)
    loss = -log_p + 0.005 * sum(p.pow(2).sum() for p in params)
    loss.backward()
    return float(loss.detach()), torch.cat([p.grad.reshape(-1) for p in params])


@pytest.mark.parametrize(
    "kind", ["dense", "sparse", "sampled", "all", "demonstrated states", "finite horizon"]
)
def test_the_adjoint_path_equals_the_autograd_path(kind):
    """``PolicyNeighbourhood.log_prob`` (the learner's module path: Eq. 5's gradient in (R, w)
    by the closed-form adjoint, pushed into the modules by their backward) gives the objective
    and parameter gradient of autograd through ``__call__`` to rounding, on the gridworld with
    an MLP reward and an MLP edge model."""
    from salnet.envs import gridworld as gw

    layout = gw.load_shipped_map("train") if kind in ("dense", "sparse") else None
    if layout is None:
        layout = gw.random_layout(4, 4, np.random.default_rng(3))
    mdp = gw.make_gridworld_mdp(layout)
    if kind == "finite horizon":
        mdp = StructuredMDP(
            mdp.dense_transitions().cpu().numpy(),
            mdp.to_dense(mdp.features).cpu().numpy(),
            mdp.edges.cpu().numpy(),
            mdp.initial.cpu().numpy(),
            0.95,
            horizon=6,
            initial_scale=float(mdp.initial.sum()),
        )
    policy = gw.expert_policy(layout)
    opts = {
        "dense": {},
        "sparse": {"dense_limit": 0},
        "sampled": {"policy_set": "sampled", "num_samples": 20, "deviations": 2},
        "all": {"policy_set": "all", "states": [0, 5, 6]},
        "demonstrated states": {"states": np.arange(0, mdp.num_states, 3)},
        "finite horizon": {},
    }[kind]
    hood = PolicyNeighbourhood(mdp, policy, **opts)
    reward, edge = MLPReward(2, hidden=8, seed=5), MLPReward(1, hidden=3, seed=6)
    f_auto, g_auto = _objective_and_grad(hood, reward, edge, mdp, fast=False)
    f_fast, g_fast = _objective_and_grad(hood, reward, edge, mdp, fast=True)
    assert abs(f_fast - f_auto) <= 1e-12 * abs(f_auto)
    assert float((g_fast - g_auto).abs().max()) <= 1e-12 * float(g_auto.abs().max())
    with torch.no_grad():  # no gradient asked: the plain evaluation, the same value
        r, w = reward(mdp.features), edge(mdp.edge_features)
        assert float(hood.log_prob(r, w)) == float(hood(r, w))


@pytest.mark.parametrize("gamma", [1.0, 0.9])
def test_the_adjoint_path_equals_autograd_on_a_layered_finite_horizon_set(gamma):
    """The layered episodic one-state set (the grasp MDP's kind): the backward recursion of
    the adjoint against autograd through ``__call__``, with an MLP reward and edge model."""
    from tests.tabular import layered_tabular

    rng = np.random.default_rng(4)
    T, phi, edges, mu0, mask = layered_tabular(rng)
    mdp = StructuredMDP(T, phi, edges, mu0, gamma, action_mask=mask, horizon=3)
    for states in (None, [0, 2, 4, 5]):
        hood = PolicyNeighbourhood(mdp, np.array([1, 0, 2, 1, 0, 1, 1, 0]), states=states)
        reward, edge = MLPReward(2, hidden=5, seed=7), MLPReward(1, hidden=2, seed=8)
        f_auto, g_auto = _objective_and_grad(hood, reward, edge, mdp, fast=False)
        f_fast, g_fast = _objective_and_grad(hood, reward, edge, mdp, fast=True)
        assert f_fast == f_auto  # the same forward: bit for bit
        assert float((g_fast - g_auto).abs().max()) <= 1e-12 * float(g_auto.abs().max())
        r = torch.randn(mdp.num_pairs, dtype=torch.float64, requires_grad=True)
        w = torch.randn(mdp.num_edges, dtype=torch.float64, requires_grad=True)
        assert torch.autograd.gradcheck(hood.log_prob, (r, w), eps=1e-6, atol=1e-8)


def test_the_adjoint_path_matches_finite_differences():
    """gradcheck of ``log_prob`` itself in (R, w), dense and sparse one-state sets."""
    mdp, demo = _tabular(S=5, A=2, K=2)
    for limit in (300, 0):
        hood = PolicyNeighbourhood(mdp, demo.policy, dense_limit=limit)
        r = torch.randn(mdp.num_pairs, dtype=torch.float64, requires_grad=True)
        w = torch.randn(mdp.num_edges, dtype=torch.float64, requires_grad=True)
        assert torch.autograd.gradcheck(hood.log_prob, (r, w), eps=1e-6, atol=1e-8)


def test_reward_of_is_exactly_the_reward_the_optimiser_saw():
    mdp, demo = _tabular(seed=1)
    rec = _Recording(PolicyNeighbourhood(mdp, demo.policy))
    model = learn(
        mdp,
        demo,
        reward_model=MLPReward(3, hidden=4, seed=3),
        edge_model=MLPReward(1, hidden=2, seed=4),
        neighbourhoods=[rec],
        l2=0.1,
        check_separable=False,
    )
    r_last, w_last = rec.seen[-1]
    assert torch.equal(model.reward_of(mdp).detach(), r_last)  # bit for bit
    assert torch.equal(model.edge_weights_of(mdp).detach(), w_last)
    # and the reported objective is the objective at those weights
    f = -rec.hood(model.reward_of(mdp), model.edge_weights_of(mdp)) + 0.05 * (
        regularizer(model.reward) + regularizer(model.edge)
    )
    assert float(f.detach()) == model.result.objective


def test_restarts_are_seeded_and_keep_the_best_fit():
    mdp, demo = _tabular(seed=2)
    kw = {"l2": 0.05, "restarts": 3, "check_separable": False, "seed": 7}
    a = learn(mdp, demo, reward_model=MLPReward(3, hidden=6, seed=0), **kw)
    b = learn(mdp, demo, reward_model=MLPReward(3, hidden=6, seed=0), **kw)
    sel = a.selection
    assert sel["criterion"] == "training objective" and len(sel["candidates"]) == 3
    objs = [c["objective"] for c in sel["candidates"]]
    assert a.result.objective == min(objs) and "lowest training objective" in sel["why"]
    assert "not concave" in sel["why"]
    assert [c["objective"] for c in b.selection["candidates"]] == objs  # reproducible
    for p, q in zip(a.parameters(), b.parameters(), strict=False):
        assert torch.equal(p, q)
    # the chosen parameters are the chosen fit's: its objective is re-obtained exactly
    hood = PolicyNeighbourhood(mdp, demo.policy)
    f = -hood(a.reward_of(mdp), a.edge_weights_of(mdp)) + 0.025 * (
        regularizer(a.reward) + regularizer(a.edge)
    )
    assert float(f.detach()) == pytest.approx(a.result.objective, rel=1e-13)
    # an affine model: concave, one fit, and the report says so
    lin = learn(mdp, demo, restarts=3, l2=0.05, check_separable=False)
    assert len(lin.selection["candidates"]) == 1 and "concave" in lin.selection["why"]


def test_reinitialize_plain_torch_modules_without_touching_the_global_rng():
    net = nn.Sequential(nn.Linear(3, 4), nn.Tanh(), nn.Linear(4, 1))
    state = torch.random.get_rng_state()
    reinitialize("reward_model", net, 11)
    first = [p.detach().clone() for p in net.parameters()]
    reinitialize("reward_model", net, 11)
    assert all(torch.equal(p, q) for p, q in zip(first, net.parameters(), strict=False))
    assert torch.equal(torch.random.get_rng_state(), state)

    class Fixed(nn.Module):
        def __init__(self):
            super().__init__()
            self.v = nn.Parameter(torch.zeros(3, dtype=torch.float64))

        def forward(self, x):
            return x @ self.v

    with pytest.raises(ValueError, match=r"restarts: reward_model \(Fixed\) has no reset"):
        reinitialize("reward_model", Fixed(), 0)


# -------------------------------------------------------------------------- several MDPs, selection
def test_several_mdps_add_their_log_likelihoods():
    (m1, d1), (m2, d2) = _tabular(seed=3), _tabular(seed=4, S=7)
    for kw in ({}, {"reward_model": MLPReward(3, hidden=3, seed=0)}):
        model = learn([(m1, d1), (m2, d2)], l2=0.2, check_separable=False, **kw)
        f = 0.0
        for m, d in ((m1, d1), (m2, d2)):
            f = f - PolicyNeighbourhood(m, d.policy)(model.reward_of(m), model.edge_weights_of(m))
        f = f + 0.1 * (regularizer(model.reward) + regularizer(model.edge))
        assert float(f.detach()) == pytest.approx(model.result.objective, rel=1e-10)
    # fixed design and autograd agree on several MDPs, and kernels see every MDP's support
    kw = {"l2": 0.2, "tol_grad": 1e-10, "tol_change": 0.0, "check_separable": False}
    pairs = [(m1, d1), (m2, d2)]
    fast = learn(pairs, reward_kernel="rbf", fixed_design=True, **kw)
    slow = learn(pairs, reward_kernel="rbf", fixed_design=False, **kw)
    assert fast.reward.support.shape[0] == m1.num_states + m2.num_states
    assert fast.result.objective == pytest.approx(slow.result.objective, rel=1e-9)
    with pytest.raises(ValueError, match="demonstrations: give either"):
        learn(pairs, d1)
    bad = StructuredMDP(*random_tabular(np.random.default_rng(0), 4, 2, 2)[:4], 0.9)
    with pytest.raises(ValueError, match=r"mdp\[1\]: features K=2"):
        learn([(m1, d1), (bad, Demonstration.full(bad, [0, 0, 0, 0]))])


def test_held_out_likelihood_chooses_l2_and_restart_and_says_why():
    train, held = _tabular(seed=5), _tabular(seed=6)
    model = learn(
        *train,
        reward_model=MLPReward(3, hidden=4, seed=0),
        l2=[1e-3, 1e-1, 10.0],
        restarts=2,
        validation=held,
        check_separable=False,
    )
    sel = model.selection
    assert sel["criterion"] == "held-out log-likelihood" and len(sel["candidates"]) == 6
    best = max(sel["candidates"], key=lambda c: c["heldout_loglik"])
    assert sel["chosen"] == {"l2": best["l2"], "restart": best["restart"]}
    assert "highest held-out log-likelihood" in sel["why"]
    hood = PolicyNeighbourhood(held[0], held[1].policy)
    ll = float(hood(model.reward_of(held[0]), model.edge_weights_of(held[0])).detach())
    assert ll == pytest.approx(best["heldout_loglik"], rel=1e-12)
    assert model.summary()["selection"]["chosen"] == sel["chosen"]
    with pytest.raises(ValueError, match="l2: 2 candidates .* need validation"):
        learn(*train, l2=[0.1, 1.0])
    # several held-out pairs add their log-likelihoods; MCE IRL selects by its own likelihood
    other = _tabular(seed=7)
    two = learn(*train, l2=[0.01, 1.0], validation=[held, other], check_separable=False)
    lls = [
        float(PolicyNeighbourhood(m, d.policy)(two.reward_of(m), two.edge_weights_of(m)).detach())
        for m, d in (held, other)
    ]
    chosen = [c for c in two.selection["candidates"] if c["l2"] == two.selection["chosen"]["l2"]]
    assert sum(lls) == pytest.approx(chosen[0]["heldout_loglik"], rel=1e-12)
    mce = learn_mce_irl(*train, l2=[0.01, 1.0], validation=held)
    assert mce.selection["criterion"] == "held-out log-likelihood"
    assert len(mce.selection["candidates"]) == 2


# ---------------------------------------------------------------------------- every learner
@pytest.mark.parametrize("method", ["sal", "maxent", "amn", "logreg", "mce_irl"])
def test_every_learner_takes_a_module(method):
    mdp, demo = _tabular(seed=8)
    model = salnet.learn(
        mdp,
        demo,
        method=method,
        reward_model=MLPReward(3, hidden=4, seed=0),
        l2=0.1,
        max_iter=50,
        **({} if method == "mce_irl" else {"check_separable": False}),
    )
    assert model.method == method and isinstance(model.reward, MLPReward)
    assert torch.isfinite(model.reward_of(mdp)).all() and model.result.iterations > 0
    assert (model.edge is None) == (method in ("maxent", "logreg", "mce_irl"))


def test_deep_mce_irl_gradient_is_exact_and_restarts_work():
    mdp, demo = _tabular(seed=9, S=5, A=2, K=2)
    net = MLPReward(2, hidden=3, seed=0)
    model = learn_mce_irl(mdp, demo, reward_model=net, l2=0.1, tol_grad=1e-9, restarts=2)
    assert len(model.selection["candidates"]) == 2
    from salnet.learning.mce_irl import expert_state_weights, soft_value_iteration

    (p, w) = expert_state_weights(mdp, demo, mdp.discount, None)
    params = [q for q in net.parameters()]
    _, _, log_pi = soft_value_iteration(mdp, model.reward_of(mdp))
    loss = -(w * log_pi[p]).sum() + 0.05 * sum(q.pow(2).sum() for q in params)
    grads = torch.autograd.grad(loss, params)
    assert max(float(g.abs().max()) for g in grads) < 1e-6
    assert float(loss.detach()) == pytest.approx(model.result.objective, rel=1e-12)


# ---------------------------------------------------------------------------- planning quality
def test_mlp_on_linear_truth_plans_as_well_as_the_linear_fit():
    """Gridworld (true reward linear in the features): the policy optimal for an MLP SAL reward
    learned on the training map does as well on the test maps as linear SAL's (the issue's
    masquerading MLP, frozen by the old fixed design, planned -29 / -312 / -27 against an
    expert's 27 / 26 / 26; salnet.experiments.studies.gridworld_modules has the Algorithm 2
    plans)."""
    from salnet.envs import gridworld as gw
    from salnet.evaluation import exact_expected_return

    layout = gw.load_shipped_map("train")
    mdp = gw.make_gridworld_mdp(layout)
    demo = Demonstration.full(mdp, gw.expert_policy(layout))
    linear = learn(mdp, demo, l2=1e-2, check_separable=False)
    deep = learn(
        mdp,
        demo,
        reward_model=MLPReward(2, hidden=8, seed=0),
        l2=1e-2,
        restarts=2,
        check_separable=False,
    )
    for name in ("test1", "test2"):
        test = gw.load_shipped_map(name)
        tmdp = gw.make_gridworld_mdp(test)
        truth = gw.true_reward(test, tmdp)

        def ret(reward, tmdp=tmdp, truth=truth):
            policy = salnet.solve(tmdp, reward).policy
            return exact_expected_return(tmdp, policy, truth, discount=0.95, horizon=100)

        expert = ret(truth)
        lin = ret(linear.reward_of(tmdp).detach())
        mlp = ret(deep.reward_of(tmdp).detach())
        assert mlp >= lin - 0.02 * abs(expert), (name, expert, lin, mlp)
        assert mlp >= expert - 0.05 * abs(expert), (name, expert, lin, mlp)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_a_module_learns_on_cuda_as_on_the_cpu():
    mdp, demo = _tabular(seed=10)
    kw = {"l2": 0.1, "check_separable": False, "tol_grad": 1e-10}
    cpu = learn(mdp, demo, reward_model=MLPReward(3, hidden=4, seed=0), **kw)
    gpu_mdp = mdp.to("cuda")
    gpu = learn(gpu_mdp, demo, reward_model=MLPReward(3, hidden=4, seed=0), **kw)
    assert next(gpu.reward.parameters()).device.type == "cuda"
    torch.testing.assert_close(
        gpu.reward_of(gpu_mdp).cpu(), cpu.reward_of(mdp).detach(), rtol=1e-6, atol=1e-6
    )


def test_the_planned_neighbourhood_takes_a_module():
    from salnet.envs import gridworld as gw

    layout = gw.random_layout(6, 6, np.random.default_rng(1))
    mdp = gw.make_gridworld_mdp(layout)
    demo = Demonstration.full(mdp, gw.expert_policy(layout))
    net = MLPReward(2, hidden=4)
    model = salnet.learn(
        mdp, demo, policy_set="one_state+planned", reward_model=net, l2=1e-2, check_separable=False
    )
    assert model.reward is net and model.planned["rounds"] >= 1
    with pytest.raises(ValueError, match="the planned loop learns from one MDP"):
        salnet.learn([(mdp, demo), (mdp, demo)], policy_set="planned")


# ---------------------------------------------------------------------------- row-wise modules
def _plain_copy(net):
    """A deep copy of ``net`` that does not declare itself row-wise (evaluated on every row)."""
    import copy

    twin = copy.deepcopy(net)
    twin.rowwise = False
    return twin


def _grad_of(hood, reward, edge, mdp):
    """Eq. 5's objective and parameter gradient through ``module_output`` (the learner's call:
    distinct rows for a row-wise module, every row otherwise) and the adjoint ``log_prob``."""
    from salnet.learning.modules import module_output

    params = [*reward.parameters(), *edge.parameters()]
    for p in params:
        p.grad = None
    r = module_output("reward_model", reward, mdp.features, mdp.num_pairs)
    w = module_output("edge_model", edge, mdp.edge_features, mdp.num_edges)
    loss = -hood.log_prob(r, w) + 0.005 * sum(p.pow(2).sum() for p in params)
    loss.backward()
    return r.detach(), float(loss.detach()), torch.cat([p.grad.reshape(-1) for p in params])


def test_rowwise_modules_run_once_per_distinct_row_with_the_same_values_and_gradient():
    """The shipped MLPs declare ``rowwise = True``: on the 10x25 gridworld (3 distinct feature
    rows of 1000 pairs) the module sees 3 rows and the gathered reward, the objective and the
    parameter gradient equal those of the same net evaluated on every row to 1e-12 relative
    (the reward itself bit for bit here; the gradient sums the duplicate rows in another order).
    A module that does not declare it (or declares anything but ``True``) sees every row."""
    from salnet.envs import gridworld as gw
    from salnet.learning.modules import feature_rows, is_rowwise

    layout = gw.load_shipped_map("train")
    mdp = gw.make_gridworld_mdp(layout)
    hood = PolicyNeighbourhood(mdp, gw.expert_policy(layout))
    reward, edge = MLPReward(2, hidden=8, seed=5), MLPReward(1, hidden=3, seed=6)
    distinct = np.unique(mdp.features.numpy(), axis=0)
    unique, inverse = feature_rows(reward, mdp.features)
    assert len(distinct) == len(unique) == 3 and mdp.num_pairs == 1000
    assert torch.equal(unique[inverse], mdp.features)
    seen = []
    reward.net[0].register_forward_pre_hook(lambda _m, args: seen.append(args[0].shape[0]))
    r_fast, f_fast, g_fast = _grad_of(hood, reward, edge, mdp)
    assert seen == [3]
    plain_r, plain_e = _plain_copy(reward), _plain_copy(edge)
    assert not is_rowwise(plain_r) and feature_rows(plain_r, mdp.features) is None
    r_plain, f_plain, g_plain = _grad_of(hood, plain_r, plain_e, mdp)
    assert seen == [3, 1000]  # the copy (hook copied with it) sees every row
    assert float((r_fast - r_plain).abs().max()) <= 1e-12 * float(r_plain.abs().max())
    assert torch.equal(r_fast, r_plain)  # observed here: the same rows give the same bits
    assert abs(f_fast - f_plain) <= 1e-12 * abs(f_plain)
    assert float((g_fast - g_plain).abs().max()) <= 1e-12 * float(g_plain.abs().max())
    truthy = _plain_copy(reward)
    truthy.rowwise = "yes"  # only True declares it
    assert not is_rowwise(truthy) and not is_rowwise(FCNReward(2, width=25, num_actions=4))


def test_block_mlp_is_rowwise_on_the_grasp_features():
    """BlockMLPReward on a layered MDP whose pairs repeat feature rows: deduplicated reward and
    gradient equal the plain ones to 1e-12 relative."""
    from salnet.learning.modules import feature_rows, module_output
    from salnet.model.nets import BlockMLPReward

    rng = np.random.default_rng(2)
    base = rng.normal(size=(7, 5))
    base[:, 0] = rng.integers(0, 2, 7)
    base[:, 3] = rng.integers(0, 2, 7)
    x = torch.as_tensor(base[rng.integers(0, 7, 60)])
    net = BlockMLPReward([([1, 2], 0), ([4], 3)], hidden=4, seed=1)
    plain = _plain_copy(net)
    assert len(feature_rows(net, x)[0]) <= 7
    outs = []
    for m in (net, plain):
        m.zero_grad()
        r = module_output("reward_model", m, x, 60)
        (r * torch.linspace(-1, 1, 60, dtype=torch.float64)).sum().backward()
        outs.append((r.detach(), torch.cat([p.grad.reshape(-1) for p in m.parameters()])))
    (r1, g1), (r2, g2) = outs
    assert float((r1 - r2).abs().max()) <= 1e-12 * float(r2.abs().max())
    assert float((g1 - g2).abs().max()) <= 1e-12 * float(g2.abs().max())


def test_reward_of_is_the_optimisers_reward_bit_for_bit_with_repeated_rows():
    """``reward_of`` takes the learner's distinct-row path: bit-equal to the last reward the
    optimiser evaluated, on the gridworld (3 distinct rows)."""
    from salnet.envs import gridworld as gw

    layout = gw.load_shipped_map("train")
    mdp = gw.make_gridworld_mdp(layout)
    demo = Demonstration.full(mdp, gw.expert_policy(layout))
    rec = _Recording(PolicyNeighbourhood(mdp, demo.policy))
    model = learn(
        mdp,
        demo,
        reward_model=MLPReward(2, hidden=4, seed=3),
        edge_model=MLPReward(1, hidden=2, seed=4),
        neighbourhoods=[rec],
        l2=0.1,
        max_iter=15,
        check_separable=False,
    )
    r_last, w_last = rec.seen[-1]
    assert torch.equal(model.reward_of(mdp).detach(), r_last)
    assert torch.equal(model.edge_weights_of(mdp).detach(), w_last)
