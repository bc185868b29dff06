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


def test_iter_test_scenes_draws_the_protocol_clouds_in_order():
    """One SeedSequence child per entry, one per object, views from the object's generator: an
    independent re-derivation of the draws, and fewer objects give a prefix of the clouds."""
    from salnet.envs.grasp import make_object
    from salnet.experiments.grasp import TEST_SEED_SALT, iter_test_scenes, resolve_test_objects

    objects = resolve_test_objects(["mug", "pot"])
    kw = {"views_per_object": 2, "n_points": 60, "n_orient": 4, "seed": 5}
    draws = list(iter_test_scenes(objects, n_test_objects=2, **kw))
    assert [(d.family, d.object, d.view) for d in draws] == [
        (f, o, v) for f in ("mug", "pot") for o in range(2) for v in range(2)
    ]
    fam_seq = np.random.SeedSequence([5, TEST_SEED_SALT]).spawn(2)[1]
    rng = np.random.default_rng(fam_seq.spawn(2)[1])
    obj = make_object("pot", rng)
    make_scene(obj, rng, n_points=60, n_orient=4)  # view 0
    expected = make_scene(obj, rng, n_points=60, n_orient=4)  # view 1
    np.testing.assert_array_equal(draws[-1].scene.points, expected.points)
    fewer = list(iter_test_scenes(objects, n_test_objects=1, **kw))
    np.testing.assert_array_equal(fewer[2].scene.points, draws[4].scene.points)  # pot 0 view 0
    assert all(d.seconds >= 0 for d in draws)


def test_grasp_figures_leave_pyplot_and_the_backend_alone(tmp_path):
    """The figures are matplotlib.figure.Figure objects: library code never imports pyplot."""
    import subprocess
    import sys

    code = (
        "import sys, matplotlib; get = lambda: dict.__getitem__(matplotlib.rcParams, 'backend')\n"
        "before = get()  # (matplotlib.get_backend() would itself resolve it through pyplot)\n"
        "from salnet.experiments.grasp import plot_fig4\n"
        "rows = [{'method': 'sal', 'family': 'mug', 'rate': 0.5, 'ci_low': 0.2, 'ci_high': 0.8}]\n"
        f"plot_fig4(rows, __import__('pathlib').Path({str(tmp_path / 'f.png')!r}), ['sal'])\n"
        "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'\n"
        "assert get() == before, (get(), before)\n"
        "print('ok')"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert res.returncode == 0 and res.stdout.strip() == "ok", res.stderr[-2000:]
    assert (tmp_path / "f.png").stat().st_size > 0


def test_roll_heuristic_is_still_importable_from_the_experiment():
    import salnet.envs.grasp
    import salnet.experiments.grasp

    assert salnet.experiments.grasp.roll_heuristic is salnet.envs.grasp.roll_heuristic
