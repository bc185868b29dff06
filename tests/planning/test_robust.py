"""Tests for salnet.planning.robust (planner=robust, issue 20): the choice maximises the
validation objective (against an independent brute force), (0, 1) and (1, 1) are always
candidates, validation draws never use an evaluation seed, determinism, refusals."""

from __future__ import annotations

import math
import zlib

import numpy as np
import pytest
import torch

from salnet.envs import gridworld as gw
from salnet.envs.noise import FeatureNoise, GridworldNoise
from salnet.evaluation.rollout import exact_expected_return
from salnet.experiments.gridworld import model_from_weights, noise_draw
from salnet.learning import LearnedModel
from salnet.model.kernels import LinearEdgeWeights, LinearReward
from salnet.planning import RobustPlanner, make_planner, plan_with_model, policy_return
from salnet.planning.robust import (
    VALIDATION_TAG,
    TemperedModel,
    temperature_group,
    validation_figure,
    validation_key,
)

TINY_MAP = """
.##..G
.##...
......
...##.
"""
H = 8


@pytest.fixture(scope="module")
def layout() -> gw.GridLayout:
    return gw.parse_map(TINY_MAP, name="tiny")


@pytest.fixture(scope="module")
def mdp(layout):
    return gw.make_gridworld_mdp(layout)


def sal_model(lam: float = 0.6) -> LearnedModel:
    """SAL-like linear model with the goal weight pinned (fixed_mask), lambda > 0."""
    reward = LinearReward(2, init=torch.tensor([1.0, -12.0], dtype=torch.float64), fixed={0: 1.0})
    edge = LinearEdgeWeights(1, init=torch.tensor([lam], dtype=torch.float64))
    model = LearnedModel(reward, edge, "sal")
    return model


def brute_force(model, mdp, noise, planner: RobustPlanner, seed: int, horizon: int):
    """J(c, k) for every candidate, independently of RobustPlanner.fit: the temperature as
    scaled weights (k theta_bad), the edge scale on the weights, exact_expected_return for (R2)."""
    per_copy, _ = brute_force_copies(model, mdp, noise, planner, seed, horizon)
    return {ck: float(np.mean(v)) for ck, v in per_copy.items()}


def brute_force_copies(model, mdp, noise, planner: RobustPlanner, seed: int, horizon: int):
    """Per candidate: the return on every validation copy (level-major order) and on the clean
    MDP (level 0), computed as in brute_force."""
    theta = model.theta.numpy()
    lam = model.lam.numpy()
    mu0 = mdp.initial
    clean = torch.as_tensor(mdp.features.numpy() @ theta)
    mass = float(mu0.sum())  # exact_expected_return takes a distribution

    def ret(m, c, k):
        th = theta.copy()
        th[1] *= k
        r = torch.as_tensor(m.features.numpy() @ th)
        w = torch.full((m.num_edges,), c * max(lam[0], 0.0), dtype=torch.float64)
        pol = planner.base_planner.plan(m, r, w, horizon).policy
        return mass * exact_expected_return(mdp, pol, clean, start=mu0 / mass, discount=1.0)

    out, at_clean = {}, {}
    for c, k in planner.candidates():
        vals = []
        for p in noise.levels:
            for d in range(planner.draws):
                m = noise.apply(mdp, p, np.random.default_rng(validation_key(seed, p, d)))
                vals.append(ret(m, c, k))
        out[(c, k)] = vals
        at_clean[(c, k)] = ret(mdp, c, k)
    return out, at_clean


@pytest.mark.parametrize("base", ["alpha_expansion", "greedy"])
def test_choice_maximises_validation_objective(mdp, base):
    model = sal_model()
    noise = GridworldNoise(levels=(0.5, 1.0))
    rp = make_planner(
        "robust",
        base=base,
        edge_scales=[0.5, 2.0],
        temperatures=[0.3],
        draws=2,
        discount=1.0,
        search="grid",
    )
    rp.fit(model, mdp, noise, seed=3, horizon=H)
    truth = brute_force(model, mdp, noise, rp, seed=3, horizon=H)
    rec = rp.record()
    table = {(r["edge_scale"], r["temperature"]): r["value"] for r in rec["table"]}
    assert set(table) == set(truth) == set(rp.candidates())
    for ck, v in truth.items():
        assert table[ck] == pytest.approx(v, rel=1e-9, abs=1e-9)
    best = max(truth.values())
    assert truth[rp.choice] == pytest.approx(best)
    # ties go to the earliest candidate in the documented order
    first_best = next(ck for ck in rp.candidates() if truth[ck] >= best - 1e-9 * abs(best))
    assert rp.choice == first_best
    assert rec["value"] >= rec["greedy_value"] - 1e-9
    assert rec["value"] >= rec["paper_value"] - 1e-9


def test_greedy_and_paper_always_candidates():
    rp = RobustPlanner(edge_scales=[0.5], temperatures=[0.2])
    cands = rp.candidates()
    assert (0.0, 1.0) in cands and (1.0, 1.0) in cands
    assert cands[0] == (0.0, 1.0)  # wins ties
    assert RobustPlanner().candidates()[0] == (0.0, 1.0)
    assert len(RobustPlanner().candidates()) == 16


def test_coordinate_search_evaluates_greedy_and_paper(mdp):
    rp = RobustPlanner(
        search="coordinate",
        edge_scales=[0.3, 3.0],
        temperatures=[0.5, 0.2],
        draws=1,
        discount=1.0,
    )
    rp.fit(sal_model(), mdp, GridworldNoise(levels=(1.0,)), seed=0, horizon=H)
    rec = rp.record()
    table = {(r["edge_scale"], r["temperature"]): r["value"] for r in rec["table"]}
    assert (0.0, 1.0) in table and (1.0, 1.0) in table
    assert rec["search"] == "coordinate"
    assert table[rp.choice] == max(table.values())


def test_validation_never_uses_an_evaluation_seed(mdp, layout):
    """Every generator the fit draws from is seeded by validation_key, and none of those
    streams equals an evaluation draw's stream (gridworld keys, any map, level or draw)."""
    seen: list[np.ndarray] = []

    class Spy(GridworldNoise):
        def apply(self, mdp_, level, rng):
            seen.append(rng.bit_generator.seed_seq.generate_state(8))
            return super().apply(mdp_, level, rng)

    seed = 0
    noise = Spy(levels=tuple(round(0.1 * i, 1) for i in range(11)))
    RobustPlanner(base="greedy", edge_scales=[0.0], temperatures=[1.0], draws=3).fit(
        sal_model(), mdp, noise, seed=seed, horizon=2
    )
    assert len(seen) == 11 * 3
    val = {s.tobytes() for s in seen}
    assert len(val) == len(seen)
    evaluation = set()
    for label in ("train", "test1", "test2", "tiny"):
        for p in [round(0.1 * i, 1) for i in range(11)]:
            for d in range(30):
                key = [seed, zlib.crc32(label.encode()), round(p * 1e6), d]
                evaluation.add(np.random.SeedSequence(key).generate_state(8).tobytes())
    assert not (val & evaluation)
    # the key's shape: 6 entries with a non-zero last one (numpy pads shorter keys with zeros)
    k = validation_key(seed, 0.5, 2)
    assert len(k) == 6 and k[-1] != 0 and VALIDATION_TAG in k
    # and no validation copy of the training map is an evaluation draw of it
    nd = noise_draw(layout, map_label="tiny", noise=1.0, draw=0, seed=seed)
    m = GridworldNoise().apply(mdp, 1.0, np.random.default_rng(validation_key(seed, 1.0, 0)))
    assert not np.allclose(m.features[::4, 1].numpy(), nd.phi2.ravel())


def test_deterministic_for_a_seed(mdp):
    def fit(seed):
        rp = RobustPlanner(draws=2, discount=1.0, edge_scales=[0.3], temperatures=[0.3])
        rec = rp.fit(sal_model(), mdp, GridworldNoise(levels=(0.6, 1.0)), seed=seed, horizon=H)
        out = rec.record()
        out.pop("seconds")
        return out

    a, b, c = fit(7), fit(7), fit(8)
    assert a == b
    assert [r["value"] for r in a["table"]] != [r["value"] for r in c["table"]]


def test_refusals(mdp):
    rp = RobustPlanner(discount=1.0)
    with pytest.raises(ValueError, match="needs a noise model"):
        rp.fit(sal_model(), mdp, None, seed=0, horizon=H)
    reward = torch.zeros(mdp.num_pairs, dtype=torch.float64)
    w = torch.zeros(mdp.num_edges, dtype=torch.float64)
    with pytest.raises(ValueError, match="not fitted"):
        rp.plan(mdp, reward, w, H)
    with pytest.raises(ValueError, match="not fitted"):
        plan_with_model(sal_model(), mdp, rp, horizon=H)
    with pytest.raises(ValueError, match="not fitted"):
        rp.record()
    with pytest.raises(ValueError, match="base"):
        RobustPlanner(base="robust")
    with pytest.raises(ValueError, match="edge_scales"):
        RobustPlanner(edge_scales=[-1.0])
    with pytest.raises(ValueError, match="temperatures"):
        RobustPlanner(temperatures=[0.0])
    with pytest.raises(ValueError, match="draws"):
        RobustPlanner(draws=0)
    with pytest.raises(ValueError, match="search"):
        RobustPlanner(search="random")
    # fitted with a temperature != 1: a bare reward vector cannot be tempered
    model = sal_model()
    rp = RobustPlanner(edge_scales=[0.0], temperatures=[1e-6], draws=1, discount=1.0)
    rp.fit(model, mdp, GridworldNoise(levels=(1.0,)), seed=0, horizon=H)
    if rp.choice[1] != 1.0:
        with pytest.raises(ValueError, match="plan_with_model"):
            rp.plan(mdp, reward, w, H)
    with pytest.raises(ValueError, match="another model"):
        plan_with_model(sal_model(), mdp, rp, horizon=H)


def test_plan_with_model_uses_the_choice(mdp):
    model = sal_model()
    rp = RobustPlanner(draws=2, discount=1.0).fit(
        model, mdp, GridworldNoise(levels=(1.0,)), seed=1, horizon=H
    )
    c, k = rp.choice
    m = GridworldNoise().apply(mdp, 0.8, np.random.default_rng(99))
    got = plan_with_model(model, m, rp, horizon=H).policy
    th = model.theta.numpy().copy()
    th[1] *= k
    r = torch.as_tensor(m.features.numpy() @ th)
    w = torch.full((m.num_edges,), c * float(model.lam[0]), dtype=torch.float64)
    want = make_planner("alpha_expansion", discount=1.0).plan(m, r, w, H).policy
    assert torch.equal(got, want)
    assert torch.equal(rp.plan_model(model, m, H).policy, want)


def test_temperature_group_and_tempered_model(mdp):
    assert temperature_group(sal_model(), 2) == (1,)
    assert temperature_group(model_from_weights([1.2, -18.0], [0.28]), 2) == (0, 1)
    model = sal_model()
    tm = TemperedModel(model, edge_scale=0.5, temperature=0.25, group=(1,))
    th = model.theta.numpy() * np.array([1.0, 0.25])
    assert torch.allclose(tm.reward_of(mdp), torch.as_tensor(mdp.features.numpy() @ th))
    assert torch.allclose(tm.edge_weights_of(mdp), 0.5 * model.edge_weights_of(mdp))
    neg = TemperedModel(sal_model(lam=-1.0), edge_scale=1.0, temperature=1.0, group=(1,))
    assert float(neg.edge_weights_of(mdp).detach().min()) == 0.0


def test_policy_return_matches_exact_expected_return(mdp, rng):
    pol = torch.as_tensor(rng.integers(0, 4, size=(5, mdp.num_states)))
    r = torch.as_tensor(rng.normal(size=mdp.num_pairs))
    mu0 = mdp.initial / mdp.initial.sum()
    want = exact_expected_return(mdp, pol, r, start=mu0, discount=0.9)
    assert policy_return(mdp, pol, r, start=mu0, discount=0.9) == pytest.approx(want)
    # stationary: the discounted value equals a long finite horizon
    stat = pol[0]
    long = exact_expected_return(mdp, stat[None].repeat(400, 1), r, start=mu0, discount=0.9)
    assert policy_return(mdp, stat, r, start=mu0, discount=0.9) == pytest.approx(long, rel=1e-9)


def test_stationary_fit_and_feature_noise(mdp):
    """A discounted task without a horizon plans stationary policies; the generic noise."""
    model = sal_model()
    noise = FeatureNoise(features=(1,), mode="add_uniform", pool="zero", levels=(1.0,))
    rp = RobustPlanner(base="greedy", draws=1, edge_scales=[0.0], temperatures=[0.5])
    rp.fit(model, mdp, noise, seed=0)
    assert rp.record()["horizon"] is None
    res = plan_with_model(model, mdp, rp)
    assert res.policy.shape == (mdp.num_states,)


def test_validation_figure(mdp):
    rp = RobustPlanner(base="greedy", draws=1, discount=1.0)
    rp.fit(sal_model(), mdp, GridworldNoise(levels=(1.0,)), seed=0, horizon=2)
    fig = validation_figure(rp.record())
    assert fig.axes


def test_for_model_restores_a_stored_choice_or_refits(mdp, monkeypatch, caplog):
    """A stored record of the same settings is used as is (no validation plan); one of other
    settings is re-fitted with a warning naming the difference; a malformed one is refused."""
    import json
    import logging

    model = sal_model()
    noise = GridworldNoise(levels=(0.6, 1.0))
    rp = RobustPlanner(draws=2, discount=1.0, edge_scales=[0.3], temperatures=[0.3])
    fitted = rp.fitted_copy(model, mdp, noise, seed=4, horizon=H)
    stored = json.loads(json.dumps(fitted.record()))  # as a checkpoint / JSON holds it
    assert stored["source"] == "fit" and stored["options"]["draws"] == 2
    assert rp.stored_mismatch(stored, mdp, noise, horizon=H) == []

    def no_fit(*args, **kwargs):
        raise AssertionError("re-fitted")

    with monkeypatch.context() as mp:
        mp.setattr(RobustPlanner, "fit", no_fit)
        again = rp.for_model(model, mdp, noise, seed=99, horizon=H, stored=stored)
    assert again.choice == fitted.choice and again.record()["source"] == "checkpoint"
    m = GridworldNoise().apply(mdp, 0.8, np.random.default_rng(5))
    assert torch.equal(
        plan_with_model(model, m, again, horizon=H).policy,
        plan_with_model(model, m, fitted, horizon=H).policy,
    )
    # another noise model / other options / another horizon: a logged re-fit
    other = GridworldNoise(levels=(1.0,))
    with caplog.at_level(logging.WARNING, logger="salnet.planning.robust"):
        refit = rp.for_model(model, mdp, other, seed=4, horizon=H, stored=stored)
    rec = refit.record()
    assert rec["source"] == "refit" and rec["levels"] == [1.0]
    assert [d.split(":")[0] for d in rec["stored_mismatch"]] == ["noise_model"]
    assert "re-fitting" in caplog.text
    rp2 = RobustPlanner(draws=1, discount=1.0, edge_scales=[0.3], temperatures=[0.3])
    assert [d.split(":")[0] for d in rp2.stored_mismatch(stored, mdp, noise, horizon=H)] == [
        "options"
    ]
    assert [d.split(":")[0] for d in rp.stored_mismatch(stored, mdp, noise, horizon=H + 1)] == [
        "horizon"
    ]
    with pytest.raises(ValueError, match="malformed stored choice"):
        rp.for_model(model, mdp, noise, seed=4, horizon=H, stored={**stored, "choice": None})
    with pytest.raises(ValueError, match="needs a noise model"):
        rp.for_model(model, mdp, None, seed=4, horizon=H, stored=stored)


@pytest.mark.parametrize(
    "options",
    [
        {"rule": "lcb"},
        {"rule": "lcb", "lcb_z": 0.5},
        {"clean_tolerance": 0.0},
        {"clean_tolerance": 0.2},
        {"clean_tolerance": 1.0},
        {"rule": "lcb", "clean_tolerance": 0.2},
    ],
)
def test_choice_rules_match_the_docstring(mdp, options):
    """(R3) by brute force: rule="lcb" maximises mean(g) - z se(g) of the paired gain over
    (0, 1); clean_tolerance keeps only candidates losing at most tau |J0(0, 1)| on the clean
    MDP; ties to the first candidate; (0, 1) is always allowed."""
    model = sal_model()
    noise = GridworldNoise(levels=(0.5, 1.0))
    rp = RobustPlanner(
        edge_scales=[0.5, 2.0],
        temperatures=[0.3, 0.05],
        draws=3,
        discount=1.0,
        search="grid",
        **options,
    )
    rp.fit(model, mdp, noise, seed=2, horizon=H)
    per_copy, at_clean = brute_force_copies(model, mdp, noise, rp, seed=2, horizon=H)
    ref = np.array(per_copy[(0.0, 1.0)])
    z = options.get("lcb_z", 2.0)
    tau = options.get("clean_tolerance")

    def score(ck):
        v = np.array(per_copy[ck])
        if options.get("rule", "mean") == "mean":
            return v.mean()
        g = v - ref
        return g.mean() - z * g.std(ddof=1) / np.sqrt(len(g))

    def allowed(ck):
        if tau is None or ck == (0.0, 1.0):
            return True
        return at_clean[(0.0, 1.0)] - at_clean[ck] <= tau * float(mdp.initial.sum())

    ok = [ck for ck in rp.candidates() if allowed(ck)]
    best = max(score(ck) for ck in ok)
    want = next(ck for ck in ok if score(ck) >= best - 1e-9 * max(1.0, abs(best)))
    assert rp.choice == want
    rec = rp.record()
    table = {(r["edge_scale"], r["temperature"]): r for r in rec["table"]}
    for ck, row in table.items():
        assert row["values"] == pytest.approx(per_copy[ck], rel=1e-9, abs=1e-9)
        assert row["score"] == pytest.approx(score(ck), rel=1e-9, abs=1e-9)
        if tau is not None:
            assert row["allowed"] == allowed(ck)
            assert row["clean_value"] == pytest.approx(at_clean[ck], rel=1e-9, abs=1e-9)
    assert rec["rule"] == options.get("rule", "mean") and rec["clean_tolerance"] == tau
    if tau == 0.0:  # nothing that loses on the clean task: only exact ties with (0, 1)
        assert at_clean[rp.choice] >= at_clean[(0.0, 1.0)]


def test_rule_option_errors():
    with pytest.raises(ValueError, match="rule"):
        RobustPlanner(rule="median")
    with pytest.raises(ValueError, match="lcb_z"):
        RobustPlanner(lcb_z=-1.0)
    with pytest.raises(ValueError, match="clean_tolerance"):
        RobustPlanner(clean_tolerance=-0.1)


def coordinate_ascent(score, edge_scales, temperatures):
    """The documented coordinate search on a table of scores: from (0, 1), the best k at the
    current c, then the best c at that k, until no change; (0, 1) and (1, 1) evaluated first;
    ties to the earliest candidate (c up, k down); returns (choice, evaluated)."""
    order = [(c, k) for c in sorted(edge_scales) for k in sorted(temperatures, reverse=True)]
    seen = {(0.0, 1.0), (1.0, 1.0)}

    def best(cands):
        seen.update(cands)
        return max(sorted(cands, key=order.index), key=lambda ck: (score[ck], -order.index(ck)))

    c, k = 0.0, 1.0
    while True:
        k2 = best([(c, y) for y in temperatures])[1]
        c2 = best([(x, k2) for x in edge_scales])[0]
        if (c2, k2) == (c, k):
            break
        c, k = c2, k2
    return best(list(seen)), seen


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_coordinate_search_is_the_documented_ascent(mdp, seed):
    model = sal_model()
    noise = GridworldNoise(levels=(0.5, 1.0))
    opts = {"edge_scales": [0.5, 2.0], "temperatures": [0.3, 0.05], "draws": 2, "discount": 1.0}
    rp = RobustPlanner(**opts, search="coordinate").fit(model, mdp, noise, seed=seed, horizon=H)
    truth = brute_force(model, mdp, noise, rp, seed=seed, horizon=H)
    choice, seen = coordinate_ascent(truth, rp.edge_scales, rp.temperatures)
    assert rp.choice == choice
    assert {(r["edge_scale"], r["temperature"]) for r in rp.record()["table"]} == seen


def test_no_positive_edge_weight_plans_every_c_as_c0(mdp):
    """A model without positive edge weights: the c > 0 rows are the (0, k) rows (no plan is
    made for them) and equal the brute force."""
    model = sal_model(lam=-0.5)
    noise = GridworldNoise(levels=(1.0,))
    rp = RobustPlanner(
        edge_scales=[0.5], temperatures=[0.3], draws=2, discount=1.0, search="grid"
    ).fit(model, mdp, noise, seed=0, horizon=H)
    truth = brute_force(model, mdp, noise, rp, seed=0, horizon=H)
    rec = rp.record()
    for r in rec["table"]:
        ck = (r["edge_scale"], r["temperature"])
        assert r["value"] == pytest.approx(truth[ck], rel=1e-9, abs=1e-9)
        assert r.get("same_as_c0", False) == (ck[0] > 0)
    assert rp.choice[0] == 0.0  # ties go to the smaller c
    assert rec["plans"] == 2 * 2 and rec["edge_plans"] == 0


# ---------------------------------------------------------------- racing over draws (R5)
def race_reference(per_copy, levels, draws, z, lines, order):
    """An independent racing line search (R5) on brute-force per-copy returns (level-major):
    ``lines(line_winner)`` drives the search; returns (choice, {candidate: draws planned})."""
    rank = {ck: i for i, ck in enumerate(order)}
    draw_of = np.array([d for _ in levels for d in range(draws)])
    planned: dict = {}

    def line(cands):
        active = sorted(set(cands), key=rank.__getitem__)
        n = 1
        while True:
            for ck in active:
                planned[ck] = max(planned.get(ck, 0), n)
            v = {ck: np.asarray(per_copy[ck])[draw_of < n] for ck in active}
            best = max(v[ck].mean() for ck in active)
            leader = next(ck for ck in active if v[ck].mean() == best)
            keep = [leader]
            for ck in active:
                if ck == leader:
                    continue
                d = v[leader] - v[ck]
                se = np.std(d, ddof=1) / np.sqrt(len(d)) if len(d) > 1 else np.nan
                if not (np.isfinite(se) and d.mean() > z * se):
                    keep.append(ck)
            active = sorted(keep, key=rank.__getitem__)
            if len(active) == 1 or n >= draws:
                return leader
            n += 1

    return lines(line), planned


@pytest.mark.parametrize("search", ["grid", "coordinate"])
@pytest.mark.parametrize("z", [0.5, 2.0])
def test_racing_matches_an_independent_race(mdp, search, z):
    """race_z: the choice and the draws planned per candidate are those of an independent
    racing search on the brute-force per-copy returns; the table's values are the brute
    force's on the copies planned (None elsewhere)."""
    model = sal_model()
    noise = GridworldNoise(levels=(0.5, 1.0))
    opts = {"edge_scales": [0.5, 2.0], "temperatures": [0.3, 0.05], "draws": 4, "discount": 1.0}
    rp = RobustPlanner(**opts, search=search, race_z=z).fit(model, mdp, noise, seed=5, horizon=H)
    per_copy, _ = brute_force_copies(model, mdp, noise, rp, seed=5, horizon=H)
    order = rp.candidates()

    def lines(line):
        if search == "grid":
            return line(order)
        c, k = 0.0, 1.0
        for _ in range(len(order)):
            k_new = line([(c, y) for y in rp.temperatures])[1]
            c_new = line([(x, k_new) for x in rp.edge_scales])[0]
            if (c_new, k_new) == (c, k):
                break
            c, k = c_new, k_new
        return (c, k)

    choice, planned = race_reference(per_copy, noise.levels, 4, z, lines, order)
    rec = rp.record()
    assert rp.choice == choice
    assert {(r["edge_scale"], r["temperature"]): r["draws_done"] for r in rec["table"]} == planned
    for r in rec["table"]:
        ck = (r["edge_scale"], r["temperature"])
        for i, v in enumerate(r["values"]):
            if i % 4 < r["draws_done"]:
                assert v == pytest.approx(per_copy[ck][i], rel=1e-9, abs=1e-9)
            else:
                assert v is None
    assert rec["plans"] == sum(2 * n for n in planned.values())
    again = RobustPlanner(**opts, search=search, race_z=z).fit(model, mdp, noise, seed=5, horizon=H)
    assert again.record()["table"] == rec["table"]  # deterministic for a seed


def test_racing_without_drops_is_the_full_objective(mdp):
    """race_z = inf drops nothing: every candidate is planned on every copy and the grid's
    choice is the full (R2) maximiser, the choice without racing."""
    model = sal_model()
    noise = GridworldNoise(levels=(0.5, 1.0))
    opts = {"edge_scales": [0.5, 2.0], "temperatures": [0.3], "draws": 2, "discount": 1.0}
    full = RobustPlanner(**opts, search="grid").fit(model, mdp, noise, seed=3, horizon=H)
    raced = RobustPlanner(**opts, search="grid", race_z=math.inf).fit(
        model, mdp, noise, seed=3, horizon=H
    )
    truth = brute_force(model, mdp, noise, full, seed=3, horizon=H)
    assert raced.choice == full.choice
    assert truth[raced.choice] == pytest.approx(max(truth.values()))
    vals = {(r["edge_scale"], r["temperature"]): r["value"] for r in raced.record()["table"]}
    assert vals == pytest.approx(truth, rel=1e-9, abs=1e-9)


def test_racing_option_errors():
    for bad in (0, -1.0, "2", True, math.nan):
        with pytest.raises(ValueError, match="race_z"):
            RobustPlanner(race_z=bad)
    with pytest.raises(ValueError, match="rule='mean'"):
        RobustPlanner(race_z=2.0, rule="lcb")
    with pytest.raises(TypeError, match="adaptive"):
        RobustPlanner(adaptive="yes")  # type: ignore[arg-type]


# ---------------------------------------------------------------- noise-level estimate (R4)
def test_gridworld_noise_level_estimate_is_the_noised_fraction(layout, mdp):
    """GridworldNoise.estimate_level: the noised states over the free pool, exactly
    round(p |pool|) / |pool| on any map with {0, 1} bad features, 0 on a clean map."""
    noise = GridworldNoise()
    values = mdp.features[mdp.state_ptr[:-1], 1].numpy()
    pool = int((values < 1).sum())
    for p in (0.0, 0.2, 0.5, 1.0):
        noised = noise.apply(mdp, p, np.random.default_rng(1))
        assert noise.estimate_level(noised, mdp) == pytest.approx(round(p * pool) / pool)
    test1 = gw.load_shipped_map("test1")
    for p in (0.0, 0.6):
        nd = noise_draw(test1, map_label="test1", noise=p, draw=0, seed=0)
        free = int((gw.make_gridworld_mdp(test1).features[:, 1] < 1).sum())
        del free
        est = noise.estimate_level(nd.mdp, mdp)
        assert (est == 0.0) if p == 0 else abs(est - p) < 0.01
    assert GridworldNoise(amplitude=0.0).estimate_level(mdp, mdp) is None
    assert GridworldNoise(pool="all").estimate_level(
        GridworldNoise(pool="all").apply(mdp, 1.0, np.random.default_rng(0)), mdp
    ) == pytest.approx(1.0)


@pytest.mark.parametrize("per", ["state", "pair"])
@pytest.mark.parametrize("pool", ["zero", "all"])
def test_feature_noise_level_estimate(mdp, per, pool):
    noise = FeatureNoise(features=(1,), pool=pool, per=per, low=0.05, high=0.2)
    units = mdp.num_states if per == "state" else mdp.num_pairs
    phi = mdp.features[:, 1].numpy()
    if per == "state":
        zero = np.ones(mdp.num_states, dtype=bool)
        np.logical_and.at(zero, mdp.pair_state.numpy(), phi == 0)
    else:
        zero = phi == 0
    size = units if pool == "all" else int(zero.sum())
    for p in (0.0, 0.3, 1.0):
        noised = noise.apply(mdp, p, np.random.default_rng(2))
        assert noise.estimate_level(noised, mdp) == pytest.approx(round(p * size) / size)
    assert FeatureNoise(features=(1,), mode="flip").estimate_level(mdp, mdp) is None


def test_adaptive_plans_greedy_on_a_clean_task_and_the_choice_on_a_noised_one(mdp):
    """adaptive=True (the default): the fit (choice, table) is the non-adaptive fit's; a task
    estimated at level 0 is planned exactly as (0, 1), a noised one as the choice."""
    model = sal_model()
    noise = GridworldNoise(levels=(0.5, 1.0))
    opts = {"edge_scales": [0.5, 2.0], "temperatures": [0.3], "draws": 2, "discount": 1.0}
    fixed = RobustPlanner(**opts, adaptive=False).fit(model, mdp, noise, seed=3, horizon=H)
    adapt = RobustPlanner(**opts).fit(model, mdp, noise, seed=3, horizon=H)
    assert adapt.adaptive and adapt.settings()["options"]["adaptive"]  # the default
    assert adapt.choice == fixed.choice != (0.0, 1.0)
    assert adapt.record()["table"] == fixed.record()["table"]
    base = make_planner("alpha_expansion", discount=1.0)
    greedy = TemperedModel(model, edge_scale=0.0, temperature=1.0, group=(1,))
    clean_plan = plan_with_model(model, mdp, adapt, horizon=H).policy
    assert torch.equal(clean_plan, plan_with_model(greedy, mdp, base, horizon=H).policy)
    assert adapt.estimated_level(mdp) == (0.0, 0.0)
    noised = noise.apply(mdp, 1.0, np.random.default_rng(99))
    assert adapt.choice_for(noised) == fixed.choice
    assert torch.equal(
        plan_with_model(model, noised, adapt, horizon=H).policy,
        plan_with_model(model, noised, fixed, horizon=H).policy,
    )
    # a stored choice keeps the estimate (the noise model and training task of for_model)
    stored = RobustPlanner(**opts, adaptive=True).for_model(
        model, mdp, noise, horizon=H, stored=adapt.record()
    )
    assert stored.record()["source"] == "checkpoint"
    assert stored.choice_for(mdp) == (0.0, 1.0)
    assert stored.choice_for(noised) == fixed.choice
    # noise the model cannot see: the choice everywhere
    blind = RobustPlanner(**opts, adaptive=True).fit(
        model, mdp, FeatureNoise(features=(1,), mode="flip", levels=(1.0,)), seed=3, horizon=H
    )
    assert blind.estimated_level(mdp) == (None, None)
    assert blind.choice_for(mdp) == blind.choice


def test_adaptive_takes_a_duck_typed_noise_model_without_an_estimate(mdp):
    """A user's own noise model (``apply``, ``levels``, ``settings``; no ``estimate_level``)
    used to crash the adaptive default at plan time; it now plans the choice everywhere, the
    same plans as ``adaptive=False``."""

    class Mine:
        levels = (0.5, 1.0)

        def __init__(self) -> None:
            self._inner = GridworldNoise(levels=self.levels)

        def apply(self, m, level, rng):
            return self._inner.apply(m, level, rng)

        def settings(self):
            return {"kind": "mine", "levels": list(self.levels)}

    model = sal_model()
    opts = {"edge_scales": [0.5, 2.0], "temperatures": [0.3], "draws": 2, "discount": 1.0}
    adapt = RobustPlanner(**opts).fit(model, mdp, Mine(), seed=3, horizon=H)
    fixed = RobustPlanner(**opts, adaptive=False).fit(model, mdp, Mine(), seed=3, horizon=H)
    assert adapt.estimated_level(mdp) == (None, None)
    assert adapt.choice_for(mdp) == adapt.choice == fixed.choice
    for task in (mdp, Mine().apply(mdp, 1.0, np.random.default_rng(5))):
        assert torch.equal(
            plan_with_model(model, task, adapt, horizon=H).policy,
            plan_with_model(model, task, fixed, horizon=H).policy,
        )
