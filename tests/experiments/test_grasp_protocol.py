"""Tests of the grasp experiment: statistics, training of each method, a small end-to-end run."""

from __future__ import annotations

import json

import numpy as np
import pytest

from salnet.envs.grasp.mdp import select_demo_grasps
from salnet.envs.grasp.scene import make_scene
from salnet.envs.grasp.truth import grasp_success
from salnet.experiments.grasp import (
    GRASP_METHODS,
    evaluate_scene,
    paired_comparisons,
    roll_heuristic,
    run_grasp_experiment,
    summarise,
    train_grasp_method,
)


def test_summarise_rows():
    recs = [
        {"method": "sal", "family": f, "success": s, "roll": 0, "on_handle": s}
        for f, s in [("mug", True), ("mug", False), ("pot", True)]
    ]
    rows = {(r["method"], r["family"]): r for r in summarise(recs, ["sal"])}
    assert rows["sal", "all"]["n"] == 3 and rows["sal", "all"]["successes"] == 2
    assert rows["sal", "mug"]["rate"] == 0.5 and rows["sal", "pot"]["ci_high"] == 1.0


@pytest.fixture(scope="module")
def small():
    rng = np.random.default_rng(0)
    scene = make_scene("mug", rng, n_points=150)
    return scene, select_demo_grasps(scene, 6, rng)


@pytest.mark.parametrize("method", GRASP_METHODS)
def test_each_method_trains_and_plans(small, method):
    scene, grasps = small
    gm = train_grasp_method(method, scene, grasps, max_iter=15)
    test = make_scene("pot", np.random.default_rng(11), n_points=150)
    ev = evaluate_scene(gm, test)
    assert ev["q0"].shape == (test.n_points,) and np.all(np.isfinite(ev["q0"]))
    if ev["roll"] is not None:
        assert 0 <= ev["point"] < test.n_points and 0 <= ev["roll"] < test.n_orient
        # the executed grasp is scored by the ground-truth geometry at that point and roll
        i, o = ev["point"], ev["roll"]
        part = None if test.part is None else test.part[[i]]
        truth = grasp_success(
            test.obj,
            test.points[[i]],
            test.normals[[i]],
            np.array([o]),
            n_orient=test.n_orient,
            part=part,
        )
        assert ev["success"] == bool(truth[0])
    else:
        assert ev["success"] is False
    if method == "logreg":
        assert np.all(ev["q0"] >= 0)  # no edges: max(R1, 0), grasp or restart


def test_grasp_training_logs_per_iteration_curves(small):
    """The grasp env logs the train/* families of every env, one point per L-BFGS iteration."""

    class Writer:
        def __init__(self):
            self.tags: dict[str, list[int]] = {}

        def add_scalar(self, tag, value, step):
            assert np.isfinite(value)
            self.tags.setdefault(tag, []).append(step)

    scene, grasps = small
    w = Writer()
    gm = train_grasp_method("sal", scene, grasps, max_iter=15, writer=w)
    assert len(w.tags["train/objective"]) == gm.model.result.iterations > 1
    assert "train/grad_norm" in w.tags


def test_roll_heuristics(small):
    scene, _ = small
    for rule in ("fewest_collisions", "pca"):
        o = roll_heuristic(scene, 3, rule)
        assert 0 <= o < scene.n_orient
    # hand-built bits: roll 5 has the fewest set bits (2), rolls 1 and 6 tie at 3
    from types import SimpleNamespace

    bits = np.zeros((1, 8, 30), bool)
    for roll, count in enumerate([9, 3, 8, 7, 10, 2, 3, 12]):
        bits[0, roll, :count] = True
    fake = SimpleNamespace(points=np.zeros((1, 3)), collision=bits)
    assert roll_heuristic(fake, 0) == 5


def test_bad_method_and_counts(small, tmp_path):
    scene, grasps = small
    with pytest.raises(ValueError, match="method"):
        train_grasp_method("svm", scene, grasps)
    with pytest.raises(ValueError, match="methods"):
        run_grasp_experiment(methods=["svm"], out_dir=tmp_path)
    with pytest.raises(ValueError, match="n_test_objects"):
        run_grasp_experiment(n_test_objects=0, out_dir=tmp_path)


def test_end_to_end_small_run_is_reproducible(tmp_path):
    """Timing lives in bench/bench_grasp_episode.py, not here (CI machines may be loaded)."""
    kw = {
        "train_family": "mug",
        "train_seed": 1,
        "test_objects": ["mug", "bucket"],
        "n_test_objects": 1,
        "views_per_object": 1,
        "methods": list(GRASP_METHODS),
        "l2": 1e-2,
        "seed": 3,
        "progress": False,
        "n_points": 150,
        "plots": True,
        "max_iter": 15,
    }
    res = run_grasp_experiment(out_dir=tmp_path / "a", **kw)
    rows = [r for r in res["summary"] if r["family"] == "all"]
    assert {r["method"] for r in rows} == set(GRASP_METHODS)
    for r in rows:
        assert r["n"] == 2 and 0.0 <= r["rate"] <= 1.0
        assert 0.0 <= r["ci_low"] <= r["rate"] <= r["ci_high"] <= 1.0
    for name in ("results.json", "results.csv", "episodes.csv", "fig4.png", "q0_sal_mug.png"):
        assert (tmp_path / "a" / name).stat().st_size > 0
    saved = json.loads((tmp_path / "a" / "results.json").read_text())
    assert saved["config"]["n_points"] == 150
    res2 = run_grasp_experiment(out_dir=tmp_path / "b", **{**kw, "plots": False})  # seeded
    key = ("method", "family", "object", "view", "point", "roll", "success")
    assert [tuple(e[k] for k in key) for e in res["episodes"]] == [
        tuple(e[k] for k in key) for e in res2["episodes"]
    ]


@pytest.mark.slow
def test_medium_run(tmp_path):
    res = run_grasp_experiment(
        test_objects=["mug", "pot"],
        n_test_objects=3,
        views_per_object=2,
        out_dir=tmp_path,
        progress=False,
        n_points=400,
        plots=False,
    )
    assert all(r["n"] == 6 for r in res["summary"] if r["family"] != "all")


def test_sal_reproduces_a_demonstrated_grasp_on_its_training_scene():
    """Regression (review): with the t = 2 completion "close", SAL's plan on the training cloud
    executes one of the six demonstrated grasps, which succeeds by ground truth."""
    from salnet.experiments.grasp import train_grasp, training_scene

    scene, grasps = training_scene(
        train_family="mug", train_seed=0, n_points=150, n_orient=8, n_demos=6
    )
    gm, _ = train_grasp("sal", scene, grasps)
    ev = evaluate_scene(gm, scene)
    assert (ev["point"], ev["roll"]) in grasps and ev["success"] is True


def test_pca_roll_heuristic_closes_across_a_straight_bar():
    """A bar along x seen from +z: the PCA rule must pick a roll whose closing axis is (nearly)
    along y, i.e. across the bar (hand-checked: with 8 rolls the best axis is within 22.5° of y)."""
    from types import SimpleNamespace

    from salnet.envs.grasp.hand import closing_direction, roll_angles

    xs = np.linspace(-0.05, 0.05, 101)
    cloud = np.stack([xs, np.zeros_like(xs), np.zeros_like(xs)], 1)
    cloud = np.concatenate([cloud, cloud + [0, 0.002, 0], cloud - [0, 0.002, 0]])  # 4 mm wide
    rolls = roll_angles(8)
    scene = SimpleNamespace(
        points=np.array([[0.0, 0.0, 0.0]]),
        normals=np.array([[0.0, 0.0, 1.0]]),
        cloud=cloud,
        rolls=rolls,
        collision=np.zeros((1, 8, 30), bool),
    )
    roll = roll_heuristic(scene, 0, "pca")
    axis = closing_direction(np.array([0.0, 0.0, 1.0]), rolls[roll])
    assert (
        abs(axis[0]) <= np.sin(np.deg2rad(22.5)) + 1e-9
        and abs(axis[1]) >= np.cos(np.deg2rad(22.5)) - 1e-9
    )
    with pytest.raises(ValueError, match="unknown rule"):
        roll_heuristic(scene, 0, "bogus")
    with pytest.raises(ValueError, match="outside"):
        roll_heuristic(scene, 5, "pca")


def test_paired_comparisons_hand_counted():
    """Five clouds only SAL solves, none only MaxEnt: b = 5, c = 0, exact two-sided McNemar
    p = 2 * 0.5**5 = 0.0625 (hand-computed); logreg ties SAL everywhere: p = 1."""
    recs = []
    for k in range(8):
        key = {"family": "mug", "object": k, "view": 0}
        recs.append({"method": "sal", "success": k < 6, **key})
        recs.append({"method": "maxent", "success": k == 0, **key})
        recs.append({"method": "logreg", "success": k < 6, **key})
    recs.append({"method": "sal", "success": None, "family": "pot", "object": 0, "view": 0})
    rows = {r["method"]: r for r in paired_comparisons(recs, ["sal", "maxent", "logreg"])}
    me = rows["maxent"]
    assert (me["n"], me["only_ref"], me["only_other"]) == (8, 5, 0)
    assert me["p_value"] == pytest.approx(0.0625) and me["rate_difference"] == pytest.approx(5 / 8)
    assert rows["logreg"]["p_value"] == 1.0 and rows["logreg"]["rate_difference"] == 0.0


def test_grasp_simulation_imports_no_learning_planning_or_experiments():
    """envs/grasp is simulation only: the Fig. 4 protocol lives once, in salnet.experiments."""
    import ast
    from pathlib import Path

    import salnet.envs.grasp as sim

    bad = []
    for path in Path(sim.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom)
                else []
            )
            bad += [
                (path.name, n)
                for n in names
                if n.startswith(("salnet.learning", "salnet.planning", "salnet.experiments"))
            ]
    assert bad == []
    assert not hasattr(sim, "run_grasp_experiment") and not hasattr(sim, "evaluate_scene")
