"""Reward / edge modules chosen by ``_target_`` in the config, trained, checkpointed and
rebuilt by evaluate.py (issue 16 item 4)."""

from __future__ import annotations

import json

import pytest
import torch
from hydra_helpers import compose_config
from omegaconf import OmegaConf

from salnet.experiments import load_checkpoint, save_checkpoint
from salnet.experiments.checkpoint import read_checkpoint
from salnet.learning import LearnedModel
from salnet.model.nets import MLPReward

TINY = ["trainer.max_iter=3", "trainer.check_separable=false", "trainer.progress=false"]
TINY_EVAL = [
    "env.eval.noise_levels=[0.0]",
    "env.eval.noise_draws=1",
    "env.eval.num_trials=50",
    "env.eval.maps=[test1]",
    "env.eval.figure_noise_levels=[0.0]",
]
MLP = [
    "method.reward_model._target_=salnet.model.nets.MLPReward",
    "+method.reward_model.hidden=[4]",
    "env.fixed_goal_weight=null",
]


def test_train_a_config_module_checkpoint_and_evaluate(entry, tmp_path):
    train, evaluate = entry
    cfg = compose_config(
        "train",
        [
            *TINY,
            *MLP,
            "method.edge_model._target_=salnet.model.nets.MLPReward",
            "+method.edge_model.hidden=2",
            "method.restarts=2",
            "logger=none",
        ],
    )
    train.train(OmegaConf.to_object(cfg), tmp_path / "train")
    saved = json.loads((tmp_path / "train" / "metrics.json").read_text())
    assert saved["selection"]["criterion"] == "training objective"
    assert saved["reward_weights"] is None  # no primal weights: a network
    payload = read_checkpoint(tmp_path / "train" / "checkpoint.pt")  # weights_only=True
    assert payload["reward"] == {
        "type": "module",
        "target": "salnet.model.nets.MLPReward",
        "args": {"hidden": [4], "in_features": 2},
    }
    assert payload["edge"]["args"] == {"hidden": 2, "in_features": 1}
    model = load_checkpoint(tmp_path / "train" / "checkpoint.pt")
    assert isinstance(model.reward, MLPReward) and model.reward.net[0].weight.shape == (4, 2)
    ecfg = compose_config(
        "evaluate",
        [f"checkpoint={tmp_path / 'train' / 'checkpoint.pt'}", "logger=none", "progress=false"]
        + TINY_EVAL,
    )
    evaluate.evaluate(OmegaConf.to_object(ecfg), tmp_path / "eval")
    recs = json.loads((tmp_path / "eval" / "results.json").read_text())["records"]
    assert len(recs) == 1 and recs[0]["method"] == "sal"


def test_config_module_errors_at_start_up(entry, tmp_path):
    train, _ = entry
    bad = compose_config(
        "train", [*TINY, "method.reward_model._target_=nowhere.Net", "env.fixed_goal_weight=null"]
    )
    with pytest.raises(
        ValueError, match=r"method.reward_model._target_: cannot import 'nowhere.Net'"
    ):
        train.train(OmegaConf.to_object(bad), tmp_path / "a")
    assert not (tmp_path / "a" / "checkpoint.pt").exists()
    pinned = compose_config("train", [*TINY, *MLP[:2]])
    with pytest.raises(ValueError, match="env.fixed_goal_weight=1.0 pins the goal weight"):
        train.train(OmegaConf.to_object(pinned), tmp_path / "b")
    grasp = compose_config("train", [*TINY, "env=grasp", *MLP[:2]])
    with pytest.raises(ValueError, match=r"env=grasp builds its own reward model"):
        train.train(OmegaConf.to_object(grasp), tmp_path / "c")


class _Shifted(torch.nn.Module):
    """A module at module level with hparams: saved by import path."""

    def __init__(self, in_features: int, shift: float = 0.0):
        super().__init__()
        self.hparams = {"in_features": in_features, "shift": shift}
        self.lin = torch.nn.Linear(in_features, 1, dtype=torch.float64)

    def forward(self, x):
        return self.lin(x)[..., 0] + self.hparams["shift"]


def test_checkpoint_of_a_user_module_and_its_errors(tmp_path):
    net = _Shifted(3, shift=0.5)
    model = LearnedModel(net, None, "maxent")
    path = save_checkpoint(tmp_path / "ok.pt", model)
    back = load_checkpoint(path)
    assert isinstance(back.reward, _Shifted) and back.reward.hparams["shift"] == 0.5
    for p, q in zip(net.parameters(), back.reward.parameters(), strict=False):
        assert torch.equal(p.detach().double(), q.detach())

    class Local(torch.nn.Module):
        def forward(self, x):
            return x.sum(-1)

    with pytest.raises(ValueError, match="defined inside a function"):
        save_checkpoint(tmp_path / "local.pt", LearnedModel(Local(), None, "maxent"))
    plain = torch.nn.Linear(3, 1)
    with pytest.raises(ValueError, match="constructor arguments of torch.nn.modules.linear.Linear"):
        save_checkpoint(tmp_path / "plain.pt", LearnedModel(plain, None, "maxent"))
    # a target that no longer imports, a state_dict that does not fit: clear errors
    payload = torch.load(path, weights_only=True)
    payload["reward"]["target"] = "tests.gone.Module"
    torch.save(payload, tmp_path / "gone.pt")
    with pytest.raises(ValueError, match="cannot rebuild its modules .*cannot import"):
        load_checkpoint(tmp_path / "gone.pt")
    payload = torch.load(path, weights_only=True)
    payload["reward"]["args"]["in_features"] = 4
    torch.save(payload, tmp_path / "misfit.pt")
    with pytest.raises(ValueError, match=r"(?s)parameters do not fit .*size mismatch"):
        load_checkpoint(tmp_path / "misfit.pt")


def test_objectworld_plugin_trains_a_module_and_reports_evd(entry, tmp_path):
    train, evaluate = entry
    small = ["env=objectworld", "env.size=6", "env.num_objects=4", "env.eval.transfer_seeds=[901]"]
    cfg = compose_config(
        "train",
        [*small, *TINY, *MLP[:2], "method.restarts=2", "logger=none", "evaluate_after=true"],
    )
    metrics = train.train(OmegaConf.to_object(cfg), tmp_path / "t")
    assert metrics["selection"]["criterion"] == "held-out log-likelihood"
    assert metrics["train_evd"] >= 0 and metrics["sal/transfer_evd"] >= 0
    ecfg = compose_config(
        "evaluate", [*small, "logger=none", f"checkpoint={tmp_path / 't' / 'checkpoint.pt'}"]
    )
    out = evaluate.evaluate(OmegaConf.to_object(ecfg), tmp_path / "e")
    assert out["sal/transfer_evd"] == pytest.approx(metrics["sal/transfer_evd"], abs=1e-12)
