"""``env=grasp`` through Hydra: composition and validation of the grasp config, a tiny
train.py + evaluate.py smoke run, the grasp checkpoint round trip, and agreement of the entry
points' Fig. 4 protocol with :func:`salnet.envs.grasp.run_grasp_experiment`."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import torch
from hydra.errors import ConfigCompositionException
from hydra_helpers import compose_config
from omegaconf import OmegaConf

from salnet.envs.grasp import GRASP_METHODS, run_grasp_experiment
from salnet.experiments.grasp import (
    load_grasp_checkpoint,
    save_grasp_checkpoint,
    train_grasp,
    training_scene,
)
from salnet.experiments.schema import EvaluateConfig, GraspEnvConfig, TrainConfig

TINY = ["env=grasp", "env.grasp.n_points=150", "env.grasp.n_test_objects=1",
        "env.grasp.views_per_object=1", "env.grasp.test_families=[mug,pot]"]


@pytest.mark.parametrize("method", GRASP_METHODS)
def test_train_config_with_env_grasp(entry, method):
    typed = OmegaConf.to_object(compose_config("train", ["env=grasp", f"method={method}"]))
    assert isinstance(typed, TrainConfig) and typed.method.name == method
    assert typed.env.name == "grasp" and isinstance(typed.env.grasp, GraspEnvConfig)
    g = typed.env.grasp
    assert (g.train_family, g.n_points, g.n_demos, g.k_points, g.k_orient) == ("mug", 2000, 6, 6, 2)
    assert g.test_families == ["mug", "pitcher", "pot", "bucket"]
    assert g.n_test_objects * g.views_per_object * len(g.test_families) == 108


def test_evaluate_config_with_env_grasp_needs_no_checkpoint(entry):
    _, evaluate = entry
    cfg = compose_config("evaluate", ["env=grasp"])
    typed = evaluate.to_evaluate_config(cfg)
    assert isinstance(typed, EvaluateConfig) and typed.checkpoint is None
    assert typed.checkpoints == [] and typed.env.grasp.eval_methods == list(GRASP_METHODS)


def test_gridworld_env_has_no_grasp_node():
    assert OmegaConf.to_object(compose_config("train", [])).env.grasp is None


@pytest.mark.parametrize("override", ["env.grasp.bogus=1", "env.grasp.n_points=many",
                                      "env.grasp.test_families=mug", "env.grasp.plots=maybe"])
def test_bad_grasp_key_or_type_fails(override):
    with pytest.raises(ConfigCompositionException):
        compose_config("train", ["env=grasp", override])


def test_unsupported_grasp_options_fail_clearly(entry, tmp_path):
    train, evaluate = entry
    cfg = OmegaConf.to_object(compose_config("train", [*TINY, "method=mce_irl", "logger=none"]))
    with pytest.raises(ValueError, match="mce_irl.*not supported"):
        train.train(cfg, tmp_path / "mce")
    cfg = evaluate.to_evaluate_config(
        compose_config("evaluate", [*TINY, "env.grasp.k_orient=0", "logger=none"]))
    with pytest.raises(ValueError, match="k_orient"):
        evaluate.evaluate(cfg, tmp_path / "k")


@pytest.mark.parametrize("kernel_c", [1.0, 3.0])
def test_grasp_checkpoint_round_trip(tmp_path, kernel_c):
    scene, grasps = training_scene(train_family="mug", train_seed=0, n_points=150, n_orient=8,
                                   n_demos=6)
    gm, metrics = train_grasp("sal", scene, grasps, max_iter=20, kernel_c=kernel_c)
    assert metrics["iterations"] >= 1 and metrics["objective"] is not None
    back = load_grasp_checkpoint(save_grasp_checkpoint(tmp_path / "c.pt", gm))
    assert back.method == "sal" and back.k_points == gm.k_points
    from salnet.envs.grasp import build_grasp_mdp

    mdp = build_grasp_mdp(scene, eig_transform=gm.eig_transform).mdp
    with torch.no_grad():
        assert torch.allclose(back.model.reward_of(mdp), gm.model.reward_of(mdp))
        assert torch.allclose(back.model.edge_weights_of(mdp), gm.model.edge_weights_of(mdp))
    (tmp_path / "bad.pt").write_bytes(b"nope")
    with pytest.raises(ValueError, match="could not be read"):
        load_grasp_checkpoint(tmp_path / "bad.pt")
    with pytest.raises(FileNotFoundError):
        load_grasp_checkpoint(tmp_path / "missing.pt")


def _check_summary(run_dir: Path, methods: set[str]) -> list[dict]:
    data = json.loads((run_dir / "results.json").read_text())
    assert {r["method"] for r in data["episodes"]} == methods and len(data["episodes"]) == 2 * len(methods)
    with (run_dir / "results.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert {(r["method"], r["family"]) for r in rows} == {
        (m, f) for m in methods for f in ("mug", "pot", "all")}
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
        cfg = OmegaConf.to_object(compose_config("train", [*TINY, f"method={method}",
                                                     "trainer.progress=false"]))
        metrics = train.train(cfg, tmp_path / method)
        saved = json.loads((tmp_path / method / "metrics.json").read_text())
        assert saved["method"] == method == metrics["method"]
        for key in ("iterations", "objective", "train_seconds", "grad_norm"):
            assert saved[key] is not None
        assert (tmp_path / method / "checkpoint.pt").is_file()
        assert (tmp_path / method / f"q0_{method}_train_mug.png").stat().st_size > 1000
        assert any((tmp_path / method / "tensorboard").iterdir())
    # retrain route (no checkpoint) versus the two checkpoints: the same models, the same rates
    cfg = evaluate.to_evaluate_config(compose_config("evaluate", [
        *TINY, "env.grasp.eval_methods=[sal,logreg]", "progress=false"]))
    retrained = evaluate.evaluate(cfg, tmp_path / "eval")
    assert _check_summary(tmp_path / "eval", {"sal", "logreg"}) == retrained
    cfg = evaluate.to_evaluate_config(compose_config("evaluate", [
        *TINY, "progress=false", "logger=none",
        f"checkpoints=[{tmp_path / 'sal' / 'checkpoint.pt'},{tmp_path / 'logreg' / 'checkpoint.pt'}]"]))
    loaded = evaluate.evaluate(cfg, tmp_path / "eval_ckpt")
    key = [(r["method"], r["family"], r["successes"]) for r in retrained]
    assert [(r["method"], r["family"], r["successes"]) for r in loaded] == key
    # the same protocol as the library's one-call experiment
    ref = run_grasp_experiment(test_families=("mug", "pot"), n_test_objects=1, views_per_object=1,
                               methods=("sal", "logreg"), n_points=150, out_dir=tmp_path / "ref",
                               progress=False, plots=False)
    assert [(r["method"], r["family"], r["successes"]) for r in ref["summary"]] == key
