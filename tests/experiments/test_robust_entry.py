"""planner=robust through the entry points (issue 20): train.py with evaluate_after and
evaluate.py on its checkpoint record the choice; an env without a noise model refuses it."""

from __future__ import annotations

import json
import logging

import pytest
import torch
from hydra_helpers import compose_config
from omegaconf import OmegaConf

TINY = [
    "trainer.max_iter=2",
    "trainer.check_separable=false",
    "trainer.progress=false",
    "logger=none",
    "env.eval.noise_levels=[1.0]",
    "env.eval.noise_draws=1",
    "env.eval.num_trials=50",
    "env.eval.maps=[test1]",
    "env.eval.figure_noise_levels=[]",
    "env.eval.plan_horizon=10",
    "env.eval.trial_length=10",
    "env.eval.robust_levels=[1.0]",
    "planner=robust",
    "planner.options.draws=1",
    "planner.options.edge_scales=[0.3]",
    "planner.options.temperatures=[0.3]",
]


def test_robust_train_and_evaluate_record_the_choice(entry, tmp_path, monkeypatch, caplog):
    train, evaluate = entry
    cfg = compose_config("train", [*TINY, "evaluate_after=true"])
    metrics = train.train(OmegaConf.to_object(cfg), tmp_path / "train")
    rec = metrics["robust"]
    assert rec["noise_model"]["kind"] == "gridworld" and rec["levels"] == [1.0]
    assert {(r["edge_scale"], r["temperature"]) for r in rec["table"]} >= {(0.0, 1.0), (1.0, 1.0)}
    assert metrics["robust_choice"]["sal"] == rec["choice"]
    results = json.loads((tmp_path / "train" / "results.json").read_text())
    assert results["robust"]["choice"] == rec["choice"]
    assert results["protocol"]["planner"] == "robust"

    ecfg = compose_config(
        "evaluate",
        [
            f"checkpoint={tmp_path / 'train' / 'checkpoint.pt'}",
            "progress=false",
            *[o for o in TINY if not o.startswith("trainer.")],
        ],
    )
    # the choice is inside checkpoint.pt, as plain data
    payload = torch.load(tmp_path / "train" / "checkpoint.pt", weights_only=True)
    assert payload["robust"]["choice"] == rec["choice"]
    assert [r["value"] for r in payload["robust"]["table"]] == [r["value"] for r in rec["table"]]
    assert payload["robust"]["seed"] == 0
    assert payload["robust"]["noise_model"] == rec["noise_model"]

    # evaluate.py plans with the stored choice: no validation plan is made (fit would raise)
    from salnet.planning.robust import RobustPlanner

    def no_fit(*args, **kwargs):
        raise AssertionError("evaluate re-fitted the stored robust choice")

    monkeypatch.setattr(RobustPlanner, "fit", no_fit)
    evaluate.evaluate(OmegaConf.to_object(ecfg), tmp_path / "eval")
    out = json.loads((tmp_path / "eval" / "evaluation.json").read_text())
    assert out["robust_choice"]["sal"] == rec["choice"]
    again = json.loads((tmp_path / "eval" / "results.json").read_text())
    assert again["robust"]["source"] == "checkpoint" and rec["source"] == "fit"
    assert [r["value"] for r in again["robust"]["table"]] == [r["value"] for r in rec["table"]]
    # the same plans as the training run's evaluation (same choice, same evaluation draws)
    assert [r["exact"] for r in again["records"]] == [r["exact"] for r in results["records"]]
    monkeypatch.undo()

    # another declared noise: a logged re-fit, recorded as such
    ecfg2 = compose_config(
        "evaluate",
        [
            f"checkpoint={tmp_path / 'train' / 'checkpoint.pt'}",
            "progress=false",
            *[o for o in TINY if not o.startswith("trainer.")],
            "env.eval.robust_levels=[0.8]",
        ],
    )
    with caplog.at_level(logging.WARNING, logger="salnet.planning.robust"):
        evaluate.evaluate(OmegaConf.to_object(ecfg2), tmp_path / "eval2")
    refit = json.loads((tmp_path / "eval2" / "results.json").read_text())["robust"]
    assert refit["source"] == "refit" and refit["levels"] == [0.8]
    assert any(line.startswith("noise_model: stored") for line in refit["stored_mismatch"])
    assert "re-fitting" in caplog.text and "noise_model: stored" in caplog.text


def test_robust_refused_without_a_noise_model(entry, tmp_path):
    train, _ = entry
    pytest.importorskip("gymnasium")
    cfg = compose_config("train", ["env=gym", "planner=robust", "logger=none"])
    with pytest.raises(ValueError, match="needs a noise model"):
        train.train(OmegaConf.to_object(cfg), tmp_path / "gym")


def test_robust_on_gym_with_a_declared_noise_model(entry, tmp_path):
    train, _ = entry
    pytest.importorskip("gymnasium")
    cfg = compose_config(
        "train",
        [
            "env=gym",
            "planner=robust",
            "logger=none",
            "evaluate_after=true",
            "trainer.progress=false",
            "env.eval.episodes=20",
            "env.noise.kind=feature",
            "env.noise.levels=[1.0]",
            "planner.options.draws=1",
            "planner.options.edge_scales=[0.3]",
            "planner.options.temperatures=[0.3]",
            "planner.options.temperature_features=noise",
            "planner.options.search=grid",
        ],
    )
    metrics = train.train(OmegaConf.to_object(cfg), tmp_path / "gym")
    rec = json.loads((tmp_path / "gym" / "results.json").read_text())["robust"]["sal"]
    payload = torch.load(tmp_path / "gym" / "checkpoint.pt", weights_only=True)
    assert payload["robust"]["choice"] == rec["choice"] == metrics["robust"]["choice"]
    assert rec["noise_model"]["kind"] == "feature" and rec["temperature_features"] == [1]
    assert metrics["robust_choice"]["sal"] == rec["choice"]
    assert len(rec["table"]) == 6  # c in {0, 0.3, 1} x k in {0.3, 1}


def test_fig2_robust_is_the_deprecated_name_of_fig2_honest(entry, caplog):
    """experiment=fig2_honest (the "honest variant" of Fig. 2, unrelated to planner=robust) is
    what experiment=fig2_robust composes to, and the old name logs a deprecation warning."""
    from salnet.experiments.runner import check_config

    new = compose_config("train", ["experiment=fig2_honest"])
    old = compose_config("train", ["experiment=fig2_robust"])
    assert new.env == old.env and new.method == old.method and new.planner == old.planner
    assert new.env.eval.noise_draws == 30 and new.env.eval.noise_pool == "all"
    assert not any(str(t).startswith("deprecated:") for t in new.tags)
    with caplog.at_level(logging.WARNING, logger="salnet.experiments.runner"):
        check_config(OmegaConf.to_object(new))
        assert "deprecated" not in caplog.text
        check_config(OmegaConf.to_object(old))
    assert "experiment=fig2_robust is experiment=fig2_honest" in caplog.text
