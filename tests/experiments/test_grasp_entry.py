"""``env=grasp`` through Hydra: composition and validation of the grasp config, a tiny
train.py + evaluate.py smoke run, the grasp checkpoint round trip, and agreement of the entry
points' Fig. 4 protocol with :func:`salnet.experiments.grasp.run_grasp_experiment`; start-up
validation of test objects (family names or mesh files)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import torch
from hydra.errors import ConfigCompositionException
from hydra_helpers import compose_config
from omegaconf import OmegaConf

from salnet.experiments.grasp import (
    GRASP_METHODS,
    GraspConfig,
    GraspEnv,
    run_grasp_experiment,
    train_grasp,
    training_scene,
)
from salnet.experiments.schema import EvaluateConfig, TrainConfig

TINY = [
    "env=grasp",
    "env.n_points=150",
    "env.eval.n_test_objects=1",
    "env.eval.views_per_object=1",
    "env.eval.test_objects=[mug,pot]",
]


@pytest.mark.parametrize("method", GRASP_METHODS)
def test_train_config_with_env_grasp(entry, method):
    typed = OmegaConf.to_object(compose_config("train", ["env=grasp", f"method={method}"]))
    assert isinstance(typed, TrainConfig) and typed.method.name == method
    assert typed.env.name == "grasp" and isinstance(typed.env, GraspConfig)
    g, e = typed.env, typed.env.eval
    assert (g.train_family, g.n_points, g.n_demos, g.k_points, g.k_orient) == ("mug", 2000, 6, 6, 2)
    assert e.test_objects == ["mug", "pitcher", "pot", "bucket"]
    assert e.n_test_objects * e.views_per_object * len(e.test_objects) == 108


def test_evaluate_config_with_env_grasp_needs_no_checkpoint(entry):
    typed = OmegaConf.to_object(compose_config("evaluate", ["env=grasp"]))
    assert isinstance(typed, EvaluateConfig) and typed.checkpoint is None
    assert typed.checkpoints == [] and typed.env.eval.methods == list(GRASP_METHODS)


def test_gridworld_env_has_no_grasp_keys():
    env = OmegaConf.to_object(compose_config("train", [])).env
    assert not hasattr(env, "n_points") and not hasattr(env.eval, "test_objects")


@pytest.mark.parametrize(
    "override",
    [
        "env.bogus=1",
        "env.n_points=many",
        "env.train_map=x",
        "env.eval.test_objects=mug",
        "env.eval.plots=maybe",
    ],
)
def test_bad_grasp_key_or_type_fails(override):
    with pytest.raises(ConfigCompositionException):
        compose_config("train", ["env=grasp", override])


@pytest.mark.parametrize(
    "override, match",
    [
        ("method=mce_irl", "mce_irl.*not supported"),
        ("env.k_orient=0", "k_orient"),
        ("env.eval.test_objects=[mug,pitchr]", "'pitchr' is neither a known family"),
        ("env.eval.test_objects=[/no/such/mesh.obj]", "mesh.obj' is neither"),
        ("env.eval.methods=[sal,svm]", "env.eval.methods"),
        ("env.train_family=cup", "env.train_family"),
        ("env.kernel_c=nan", "env.kernel_c: expected a finite number"),
    ],
)
def test_bad_grasp_settings_fail_at_start_up(entry, tmp_path, override, match):
    """Validation happens before any training: no run folder is even created. Value checks
    fire when the typed config is built (``__post_init__``), resource checks (files, meshes)
    and the method when the run starts."""
    train, evaluate = entry
    with pytest.raises(ValueError, match=match):
        cfg = OmegaConf.to_object(compose_config("train", [*TINY, override, "logger=none"]))
        train.train(cfg, tmp_path / "t")
    if not override.startswith("method"):
        with pytest.raises(ValueError, match=match):
            cfg = OmegaConf.to_object(compose_config("evaluate", [*TINY, override, "logger=none"]))
            evaluate.evaluate(cfg, tmp_path / "e")
    assert not (tmp_path / "t").exists() and not (tmp_path / "e").exists()


def test_mesh_file_as_test_object(entry, tmp_path):
    """A user's mesh (here: a generated mug exported to OBJ) is a test object by path; without
    face labels it is planned on but not scored (success unknown)."""
    import numpy as np
    import trimesh

    from salnet.envs.grasp import make_object

    obj = make_object("mug", np.random.default_rng(5))
    path = tmp_path / "my_mug.obj"
    trimesh.Trimesh(obj.mesh.vertices, obj.mesh.faces).export(path)
    _, evaluate = entry
    cfg = OmegaConf.to_object(
        compose_config(
            "evaluate",
            [
                *TINY,
                f"env.eval.test_objects=[mug,{path}]",
                "env.eval.methods=[logreg]",
                "env.eval.plots=false",
                "logger=none",
                "progress=false",
            ],
        )
    )
    evaluate.evaluate(cfg, tmp_path / "e")
    data = json.loads((tmp_path / "e" / "results.json").read_text())
    fams = {(r["family"], r["success"] is None) for r in data["episodes"]}
    assert fams == {("mug", False), ("my_mug", True)}
    assert {r["family"] for r in data["summary"]} == {"mug", "all"}


def test_mesh_units_are_checked_at_start_up_and_mesh_options_fix_them(entry, tmp_path):
    """The same mug exported in centimetres is refused before any training (the loader says
    which unit it seems to be in); ``env.eval.mesh_options.scale=0.01`` makes it usable."""
    import numpy as np
    import trimesh

    from salnet.envs.grasp import make_object

    obj = make_object("mug", np.random.default_rng(5))
    path = tmp_path / "mug_cm.obj"
    trimesh.Trimesh(obj.mesh.vertices * 100, obj.mesh.faces).export(path)
    _, evaluate = entry
    base = [
        *TINY,
        f"env.eval.test_objects=[{path}]",
        "env.eval.methods=[logreg]",
        "env.eval.plots=false",
        "logger=none",
        "progress=false",
    ]
    cfg = OmegaConf.to_object(compose_config("evaluate", base))
    with pytest.raises(ValueError, match=r"mug_cm.obj' could not be used .*centimetres"):
        evaluate.evaluate(cfg, tmp_path / "refused")
    assert not (tmp_path / "refused").exists()
    cfg = OmegaConf.to_object(
        compose_config("evaluate", [*base, "env.eval.mesh_options.scale=0.01"])
    )
    evaluate.evaluate(cfg, tmp_path / "e")
    data = json.loads((tmp_path / "e" / "results.json").read_text())
    assert {r["family"] for r in data["episodes"]} == {"mug_cm"}


@pytest.mark.parametrize("kernel_c", [1.0, 3.0])
def test_grasp_checkpoint_round_trip(tmp_path, kernel_c):
    scene, grasps = training_scene(
        train_family="mug", train_seed=0, n_points=150, n_orient=8, n_demos=6
    )
    gm, metrics = train_grasp("sal", scene, grasps, max_iter=20, kernel_c=kernel_c)
    assert metrics["iterations"] >= 1 and metrics["objective"] is not None
    env = GraspEnv(GraspConfig())
    back = env.load(env.save(tmp_path / "c.pt", gm))
    assert back.method == "sal" and back.k_points == gm.k_points
    from salnet.envs.grasp import build_grasp_mdp

    mdp = build_grasp_mdp(scene, eig_transform=gm.eig_transform).mdp
    with torch.no_grad():
        assert torch.allclose(back.model.reward_of(mdp), gm.model.reward_of(mdp))
        assert torch.allclose(back.model.edge_weights_of(mdp), gm.model.edge_weights_of(mdp))
    (tmp_path / "bad.pt").write_bytes(b"nope")
    with pytest.raises(ValueError, match="bad.pt.*could not be read"):
        env.load(tmp_path / "bad.pt")
    with pytest.raises(FileNotFoundError):
        env.load(tmp_path / "missing.pt")
    from salnet.experiments.checkpoint import save_checkpoint
    from salnet.experiments.gridworld import model_from_weights

    save_checkpoint(tmp_path / "grid.pt", model_from_weights([1.0, -2.0]), env="gridworld")
    with pytest.raises(
        ValueError,
        match="grid.pt' was trained on env=gridworld, not env=grasp; evaluate it with "
        "env=gridworld",
    ):
        env.load(tmp_path / "grid.pt")


def _check_summary(run_dir: Path, methods: set[str]) -> list[dict]:
    data = json.loads((run_dir / "results.json").read_text())
    assert {r["method"] for r in data["episodes"]} == methods and len(data["episodes"]) == 2 * len(
        methods
    )
    with (run_dir / "results.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert {(r["method"], r["family"]) for r in rows} == {
        (m, f) for m in methods for f in ("mug", "pot", "all")
    }
    for r in rows:
        rate, lo, hi = float(r["rate"]), float(r["ci_low"]), float(r["ci_high"])
        assert 0.0 <= lo <= rate <= hi <= 1.0
    assert (run_dir / "fig4.png").stat().st_size > 1000
    for m in methods:
        for name in (f"q0_{m}_mug.png", f"q0_{m}_pot.png", f"q0_{m}_train_mug.png"):
            assert (run_dir / name).stat().st_size > 1000
    assert any((run_dir / "tensorboard").iterdir())
    return data["summary"]


def test_train_and_evaluate_smoke(entry, tmp_path):
    train, evaluate = entry
    for method in ("sal", "logreg"):
        cfg = OmegaConf.to_object(
            compose_config("train", [*TINY, f"method={method}", "trainer.progress=false"])
        )
        metrics = train.train(cfg, tmp_path / method)
        saved = json.loads((tmp_path / method / "metrics.json").read_text())
        assert saved["method"] == method == metrics["method"]
        for key in ("iterations", "objective", "train_seconds", "grad_norm"):
            assert saved[key] is not None
        assert (tmp_path / method / "checkpoint.pt").is_file()
        assert (tmp_path / method / f"q0_{method}_train_mug.png").stat().st_size > 1000
        assert any((tmp_path / method / "tensorboard").iterdir())
    # retrain route (no checkpoint) versus the two checkpoints: the same models, the same rates
    cfg = OmegaConf.to_object(
        compose_config("evaluate", [*TINY, "env.eval.methods=[sal,logreg]", "progress=false"])
    )
    evaluate.evaluate(cfg, tmp_path / "eval")
    retrained = _check_summary(tmp_path / "eval", {"sal", "logreg"})
    cfg = OmegaConf.to_object(
        compose_config(
            "evaluate",
            [
                *TINY,
                "progress=false",
                "logger=none",
                "checkpoints=[{},{}]".format(
                    tmp_path / "sal" / "checkpoint.pt", tmp_path / "logreg" / "checkpoint.pt"
                ),
            ],
        )
    )
    evaluate.evaluate(cfg, tmp_path / "eval_ckpt")
    loaded = json.loads((tmp_path / "eval_ckpt" / "results.json").read_text())["summary"]
    key = [(r["method"], r["family"], r["successes"]) for r in retrained]
    assert [(r["method"], r["family"], r["successes"]) for r in loaded] == key
    # the same protocol as the library's one-call experiment
    ref = run_grasp_experiment(
        test_objects=("mug", "pot"),
        n_test_objects=1,
        views_per_object=1,
        methods=("sal", "logreg"),
        n_points=150,
        out_dir=tmp_path / "ref",
        progress=False,
        plots=False,
    )
    assert [(r["method"], r["family"], r["successes"]) for r in ref["summary"]] == key


def _export_mug(tmp_path, name):
    """A generated mug written as OBJ (faces kept in order) and its true face labels."""
    import numpy as np
    import trimesh

    from salnet.envs.grasp import make_object

    obj = make_object("mug", np.random.default_rng(5))
    path = tmp_path / f"{name}.obj"
    trimesh.Trimesh(obj.mesh.vertices, obj.mesh.faces, process=False).export(path)
    return path, obj.face_part


def test_mesh_file_with_sibling_face_labels_is_scored(entry, tmp_path):
    """``<stem>.labels.npy`` beside a mesh gives its ground truth (face labels alone, no
    centrelines): the mesh is then scored, and its episodes agree with the success table of the
    same object loaded through the API with those labels."""
    import numpy as np

    from salnet.envs.grasp import load_object
    from salnet.experiments.grasp import mesh_labels_path, resolve_test_objects

    path, face_part = _export_mug(tmp_path, "my_mug")
    assert mesh_labels_path(path) == tmp_path / "my_mug.labels.npy"
    np.save(tmp_path / "my_mug.labels.npy", face_part)
    resolved = resolve_test_objects([str(path)])["my_mug"]
    reference = load_object(path, face_part)
    np.testing.assert_array_equal(resolved.face_part, reference.face_part)
    assert resolved.has_face_labels and not resolved.handle_centrelines
    _, evaluate = entry
    cfg = OmegaConf.to_object(
        compose_config(
            "evaluate",
            [
                *TINY,
                f"env.eval.test_objects=[{path}]",
                "env.eval.methods=[logreg]",
                "env.eval.plots=false",
                "logger=none",
                "progress=false",
            ],
        )
    )
    evaluate.evaluate(cfg, tmp_path / "e")
    data = json.loads((tmp_path / "e" / "results.json").read_text())
    assert all(r["success"] is not None for r in data["episodes"])
    assert {r["family"] for r in data["summary"]} == {"my_mug", "all"}


@pytest.mark.parametrize(
    "content, match",
    [
        ("wrong_length", r"my_mug.labels.npy' could not be used .*one entry per face"),
        ("floats", r"my_mug.labels.npy': expected a 1-D integer array"),
        ("text", r"my_mug.labels.npy' is not a readable .npy array"),
        ("values", r"face_part values must be 0 or 1"),
    ],
)
def test_bad_face_label_file_fails_at_start_up(entry, tmp_path, content, match):
    import numpy as np

    path, face_part = _export_mug(tmp_path, "my_mug")
    labels = tmp_path / "my_mug.labels.npy"
    if content == "wrong_length":
        np.save(labels, face_part[:-1])
    elif content == "floats":
        np.save(labels, face_part.astype(float))
    elif content == "values":
        np.save(labels, face_part * 2)
    else:
        labels.write_text("0 1 0\n")
    train, _ = entry
    cfg = OmegaConf.to_object(
        compose_config("train", [*TINY, f"env.eval.test_objects=[{path}]", "logger=none"])
    )
    with pytest.raises(ValueError, match=match):
        train.train(cfg, tmp_path / "t")
    assert not (tmp_path / "t").exists()


def test_a_mesh_manifest_carries_per_mesh_scale_up_axis_and_labels(entry, tmp_path, caplog):
    """A folder of assorted meshes is one run: a manifest gives each its own unit, up axis and
    label file (issue 15 item 5); each mesh loads exactly as load_object with those options, a
    y-up file read as z-up is warned about with the fix, and bad entries name the key."""
    import logging

    import numpy as np
    import trimesh

    from salnet.envs.grasp import load_object
    from salnet.experiments.grasp import resolve_test_objects

    path, face_part = _export_mug(tmp_path, "mug_m")
    mesh = trimesh.load(path, process=False)
    cm = tmp_path / "mug_cm.obj"
    trimesh.Trimesh(mesh.vertices * 100, mesh.faces, process=False).export(cm)
    rot = trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0])  # z-up -> y-up file
    yup = tmp_path / "mug_yup.obj"
    trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).apply_transform(rot).export(yup)
    np.save(tmp_path / "labels_for_cm.npy", face_part)
    manifest = tmp_path / "meshes.yaml"
    manifest.write_text(
        "meshes:\n"
        "  - {path: mug_cm.obj, scale: 0.01, labels: labels_for_cm.npy}\n"
        "  - {path: mug_yup.obj, up_axis: y, label: upright}\n"
        "  - mug_m.obj\n"
    )
    np.save(tmp_path / "mug_m.labels.npy", face_part)
    objs = resolve_test_objects([str(manifest)])
    assert set(objs) == {"mug_cm", "upright", "mug_m"}
    ref = load_object(cm, face_part, scale=0.01)
    np.testing.assert_allclose(objs["mug_cm"].mesh.vertices, ref.mesh.vertices)
    np.testing.assert_array_equal(objs["mug_cm"].face_part, face_part)
    assert objs["mug_m"].has_labels and not objs["upright"].has_labels
    np.testing.assert_allclose(
        objs["upright"].mesh.bounds, load_object(yup, up_axis="y").mesh.bounds, atol=1e-12
    )
    # the y-up file read as z-up lies on its side: warned, with the fixing option
    lying = tmp_path / "lying.json"
    lying.write_text('{"meshes": [{"path": "mug_yup.obj"}]}')
    with caplog.at_level(logging.WARNING):
        resolve_test_objects([str(lying)])
    assert "may lie on its side" in caplog.text and "up_axis: " in caplog.text
    bad = tmp_path / "bad.json"
    for content, match in [
        ('{"meshes": [{"path": "mug_m.obj", "colour": 1}]}', r"meshes\[0\]: unknown key"),
        ('{"meshes": [{"path": "nope.obj"}]}', r"meshes\[0\]\.path: .* is not a file"),
        ('{"meshes": [{"path": "mug_m.obj", "scale": "big"}]}', r"meshes\[0\]\.scale: expected"),
        (
            '{"meshes": [{"path": "mug_cm.obj"}]}',
            r"centimetres.*'scale' / 'up_axis' in meshes\[0\]",
        ),
        ("[]", "expected a non-empty list under 'meshes'"),
    ]:
        bad.write_text(content)
        with pytest.raises(ValueError, match=match):
            resolve_test_objects([str(bad)])
    # from the CLI: one entry, every mesh evaluated, the manifest's files part of the identity
    _, evaluate = entry
    cfg = OmegaConf.to_object(
        compose_config(
            "evaluate",
            [
                *TINY,
                f"env.eval.test_objects=[{manifest}]",
                "env.eval.methods=[logreg]",
                "env.eval.plots=false",
                "logger=none",
                "progress=false",
            ],
        )
    )
    evaluate.evaluate(cfg, tmp_path / "e")
    data = json.loads((tmp_path / "e" / "results.json").read_text())
    assert {r["family"] for r in data["episodes"]} == {"mug_cm", "upright", "mug_m"}


@pytest.mark.parametrize("method", ["sal", "logreg"])
def test_grasp_training_passes_every_trainer_and_method_setting(
    entry, tmp_path, monkeypatch, method
):
    # env=grasp used to drop policy_set, tol_grad, tol_change, check_separable and progress:
    # the learner must receive what the config says.
    import salnet.experiments.grasp.train as grasp_train

    seen = []
    real = grasp_train.learn

    def spy(*args, **kwargs):
        seen.append(kwargs)
        return real(*args, **kwargs)

    monkeypatch.setattr(grasp_train, "learn", spy)
    overrides = [
        *TINY,
        f"method={method}",
        "trainer.max_iter=7",
        "trainer.tol_grad=1e-5",
        "trainer.tol_change=1e-9",
        "trainer.check_separable=false",
        "trainer.progress=false",
        "logger=none",
    ]
    cfg = OmegaConf.to_object(compose_config("train", overrides))
    entry[0].train(cfg, tmp_path / "run")
    (kw,) = seen
    assert kw["max_iter"] == 7 and kw["tol_grad"] == 1e-5 and kw["tol_change"] == 1e-9
    assert kw["check_separable"] is False and kw["progress"] is False
    assert kw["policy_set"] == cfg.method.policy_set
    # an unknown policy set is refused by name when the config is built, not dropped
    with pytest.raises(ValueError, match="method.policy_set"):
        OmegaConf.to_object(compose_config("train", [*overrides, "method.policy_set=bogus"]))
