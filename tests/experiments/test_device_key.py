"""The ``device`` key of train.py / evaluate.py (issues 16 item 5, 18 item 5): checked at
start-up, ``device=cpu`` is the default run bit for bit, recorded in the config and metrics;
CUDA runs are tested where a GPU exists."""

from __future__ import annotations

import json

import pytest
import torch
from hydra_helpers import compose_config
from omegaconf import OmegaConf

from salnet.experiments import load_checkpoint
from salnet.experiments.checkpoint import read_checkpoint
from salnet.experiments.runner import check_config
from salnet.experiments.schema import EvaluateConfig, TrainConfig

TINY = ["trainer.max_iter=3", "trainer.check_separable=false", "trainer.progress=false"]
MLP = [
    "method.reward_model._target_=salnet.model.nets.MLPReward",
    "+method.reward_model.hidden=[4]",
    "env.fixed_goal_weight=null",
    "logger=none",
]


@pytest.mark.parametrize("bad", ["gpu", "CUDA", "cuda:", "cuda:x", "", 0, None])
def test_the_device_key_is_checked_by_name(bad):
    with pytest.raises(ValueError, match=r"device: expected 'cpu', 'cuda' or 'cuda:N', got"):
        TrainConfig(device=bad)
    with pytest.raises(ValueError, match=r"device: expected 'cpu', 'cuda' or 'cuda:N'"):
        EvaluateConfig(device=bad)
    for good in ("cpu", "cuda", "cuda:1"):  # spelling only; availability is the runner's
        assert TrainConfig(device=good).device == good


def test_cuda_without_cuda_is_a_start_up_error_naming_the_key(entry, monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    for script in ("train", "evaluate"):
        cfg = OmegaConf.to_object(compose_config(script, ["device=cuda", "logger=none"]))
        with pytest.raises(ValueError, match=r"device=cuda: CUDA is not available here"):
            check_config(cfg)


def test_cuda_is_refused_where_the_env_or_the_script_does_not_use_it(entry, monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)  # as if a GPU were there
    cfg = OmegaConf.to_object(compose_config("train", ["env=grasp", "device=cuda"]))
    with pytest.raises(ValueError, match=r"device=cuda: env=grasp learns on \['cpu'\] only"):
        check_config(cfg)
    cfg = OmegaConf.to_object(compose_config("evaluate", ["device=cuda:0", "weights=sal_paper"]))
    with pytest.raises(ValueError, match=r"device=cuda:0: evaluate.py plans and evaluates on"):
        check_config(cfg)
    cfg = OmegaConf.to_object(compose_config("train", ["device=cuda"]))
    assert check_config(cfg).device == "cuda"  # the gridworld learns on CUDA


def test_device_cpu_is_the_default_run_bit_for_bit_and_is_recorded(entry, tmp_path):
    train, _ = entry
    runs = {}
    for name, extra in (("default", []), ("cpu", ["device=cpu"])):
        cfg = OmegaConf.to_object(compose_config("train", [*TINY, *MLP, *extra]))
        assert cfg.device == "cpu"
        train.train(cfg, tmp_path / name)
        runs[name] = (
            load_checkpoint(tmp_path / name / "checkpoint.pt"),
            json.loads((tmp_path / name / "metrics.json").read_text()),
        )
    (a, ma), (b, mb) = runs["default"], runs["cpu"]
    for (k, x), (_, y) in zip(a.state_dict().items(), b.state_dict().items(), strict=True):
        assert torch.equal(x, y), k
    drop = {"run_seconds", "train_seconds", "wall_seconds", "seconds"}
    assert {k: v for k, v in ma.items() if k not in drop} == {
        k: v for k, v in mb.items() if k not in drop
    }
    assert ma["device"] == mb["device"] == "cpu"
    # the run's config, stored with the checkpoint, records it
    assert read_checkpoint(tmp_path / "cpu" / "checkpoint.pt")["config"]["device"] == "cpu"


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_train_on_cuda_learns_the_cpu_model(entry, tmp_path):
    train, _ = entry
    models = {}
    for device in ("cpu", "cuda"):
        cfg = OmegaConf.to_object(
            compose_config(
                "train",
                [
                    "trainer.max_iter=50",
                    "trainer.progress=false",
                    "logger=none",
                    f"device={device}",
                ],
            )
        )
        train.train(cfg, tmp_path / device)
        metrics = json.loads((tmp_path / device / "metrics.json").read_text())
        assert metrics["device"] == device
        models[device] = load_checkpoint(tmp_path / device / "checkpoint.pt")
    for (k, x), (_, y) in zip(
        models["cpu"].state_dict().items(), models["cuda"].state_dict().items(), strict=True
    ):
        assert y.device.type == "cpu", k  # the checkpoint is on the CPU
        torch.testing.assert_close(y, x, rtol=1e-6, atol=1e-6)
