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
