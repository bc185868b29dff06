"""salnet.experiments.studies.grasp_structure (``structure_benefit --envs grasp``): every row
plans on the same clouds, and its rates and paired differences recount from the per-cloud
episodes; the clouds are the Fig. 4 protocol's (``iter_test_scenes``)."""

from __future__ import annotations

import numpy as np
import pytest

from salnet.experiments.studies import grasp_structure as gs

pytest.importorskip("embreex")


@pytest.mark.parametrize(
    ("key", "value", "match"),
    [
        ("grasp_objects", 0, "grasp_objects: expected an integer >= 1, got 0"),
        ("grasp_objects", 10, "grasp_objects: expected at most 9, got 10"),
        ("grasp_views", True, "grasp_views: expected an integer >= 1, got True"),
        ("l2", -1.0, "l2: expected a number > 0, got -1.0"),
    ],
)
def test_options_reject_bad_values(key, value, match):
    with pytest.raises(ValueError, match=match):
        gs.GraspStructureOptions(**{key: value})


@pytest.mark.slow
def test_reduced_grasp_rows_recount_from_episodes():
    res = gs.run(gs.GraspStructureOptions(seed=0, l2=1e-2, grasp_objects=1, grasp_views=1))
    eps = res["episodes"]
    clouds = {(e["family"], e["object"], e["view"]) for e in eps}
    assert len(clouds) == res["protocol"]["clouds"] == len(gs.FAMILIES)
    labels = [r[0] for r in gs.GRASP_ROWS]
    succ = {
        lab: {
            (e["family"], e["object"], e["view"]): float(e["success"])
            for e in eps
            if e["method"] == lab
        }
        for lab in labels
    }
    assert all(set(v) == clouds for v in succ.values())  # every row on every cloud
    for row in res["grasp_rows"]:
        mine = np.array([succ[row["row"]][c] for c in sorted(clouds)])
        ref = np.array([succ["MaxEnt"][c] for c in sorted(clouds)])
        assert row["rate"] == pytest.approx(mine.mean())
        assert row["vs_maxent"] == pytest.approx((mine - ref).mean())
    assert res["models"]["maxent"]["lambda"] == []
    assert res["models"]["sal_planned"]["planned"]["rounds"] >= 1


def test_mlp_options_are_checked_and_add_the_mlp_rows():
    assert gs.GraspStructureOptions().rows == gs.GRASP_ROWS
    assert gs.GraspStructureOptions(mlp=True).rows == gs.GRASP_ROWS + gs.MLP_ROWS
    with pytest.raises(ValueError, match="mlp_hidden: expected an integer >= 1, got 0"):
        gs.GraspStructureOptions(mlp=True, mlp_hidden=0)
    with pytest.raises(ValueError, match="mlp: expected True or False, got 'yes'"):
        gs.GraspStructureOptions(mlp="yes")
    with pytest.raises(ValueError, match="mlp_select: selects among the MLP fits; give mlp"):
        gs.GraspStructureOptions(mlp_select=True)
    with pytest.raises(ValueError, match=r"mlp_l2: expected numbers > 0, got \[0.1, 0.0\]"):
        gs.GraspStructureOptions(mlp=True, mlp_select=True, mlp_l2=(0.1, 0.0))
    with pytest.raises(ValueError, match="mlp_restarts: expected an integer >= 1, got 0"):
        gs.GraspStructureOptions(mlp=True, mlp_select=True, mlp_restarts=0)
    with pytest.raises(ValueError, match="validation_seed: expected an integer >= 1, got 0"):
        gs.GraspStructureOptions(mlp=True, mlp_select=True, validation_seed=0)


def test_grasp_mlp_selection_on_a_held_out_object_is_its_log_likelihood():
    """train_grasp with a held-out object (another mug, its own six demonstrated grasps): the
    l2 candidates x restarts are fitted, and the chosen one has the highest held-out
    log-likelihood, which recomputes from Eq. 3 on the held-out MDP (built with the training
    feature transform) at the chosen model's reward and edge weights; the classifiers take a
    held-out labelled object the same way."""
    import torch

    from salnet.envs.grasp import build_grasp_mdp, grasp_demonstrations
    from salnet.experiments.grasp import train_grasp, training_scene
    from salnet.model.likelihood import PolicyNeighbourhood

    small = {"n_points": 150, "n_orient": 8, "n_demos": 6}
    scene, grasps = training_scene(train_family="mug", train_seed=0, **small)
    held = training_scene(train_family="mug", train_seed=1, **small)
    gm, metrics = train_grasp(
        "sal",
        scene,
        grasps,
        reward="mlp",
        mlp_hidden=3,
        l2=[1e-2, 1.0],
        restarts=2,
        validation=[held],
        max_iter=8,
        check_separable=False,
    )
    sel = gm.model.selection
    assert sel["criterion"] == "held-out log-likelihood" == metrics["selection"]["criterion"]
    cands = sel["candidates"]
    assert [(c["l2"], c["restart"]) for c in cands] == [(0.01, 0), (0.01, 1), (1.0, 0), (1.0, 1)]
    best = max(cands, key=lambda c: c["heldout_loglik"])
    assert sel["chosen"] == {"l2": best["l2"], "restart": best["restart"]}
    g = build_grasp_mdp(held[0], eig_transform=gm.eig_transform)
    demos = grasp_demonstrations(g, held[1])
    with torch.no_grad():
        r, w = gm.model.reward_of(g.mdp), gm.model.edge_weights_of(g.mdp)
        ll = sum(float(PolicyNeighbourhood(g.mdp, d.policy, states=d.states)(r, w)) for d in demos)
    assert ll == pytest.approx(best["heldout_loglik"], rel=1e-9)
    lab, _ = train_grasp("logreg", scene, grasps, l2=[1e-2, 1.0], validation=[held], max_iter=5)
    assert lab.model.selection["criterion"] == "held-out log-likelihood"
    assert len(lab.model.selection["candidates"]) == 2


@pytest.mark.slow
def test_mlp_rows_plan_on_the_same_clouds_and_recount():
    res = gs.run(gs.GraspStructureOptions(grasp_objects=1, grasp_views=1, mlp=True, mlp_max_iter=5))
    eps = res["episodes"]
    clouds = sorted({(e["family"], e["object"], e["view"]) for e in eps})
    assert len(clouds) == len(gs.FAMILIES)
    for label, _, _ in gs.MLP_ROWS:
        mine = [e for e in eps if e["method"] == label]
        assert sorted((e["family"], e["object"], e["view"]) for e in mine) == clouds
        row = next(r for r in res["grasp_rows"] if r["row"] == label)
        assert row["rate"] == pytest.approx(np.mean([float(e["success"]) for e in mine]))
    assert res["models"]["sal_mlp"]["reward"] == "mlp"
    assert res["models"]["sal_mlp"]["iterations"] <= 5
    assert res["models"]["maxent_mlp"]["lambda"] == []
