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
    # an env that builds its own reward model refuses modules and restarts, naming the keys
    import toy_env

    from salnet.experiments.modules import check_method_modules
    from salnet.experiments.schema import MethodConfig

    toy = toy_env.ToyEnv(toy_env.ToyConfig())
    spec = {"_target_": "salnet.model.nets.MLPReward"}
    with pytest.raises(
        ValueError,
        match=r"\['method.reward_model', 'method.restarts'\]: env=toy builds its own reward "
        r"model .*envs that do: env=grasp, env=gridworld",
    ):
        check_method_modules(MethodConfig(reward_model=spec, restarts=2), toy)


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


# ----------------------------------------------------------------------------- env=grasp
GRASP = [
    "env=grasp",
    "env.n_points=150",
    "env.eval.n_test_objects=1",
    "env.eval.views_per_object=1",
    "env.eval.test_objects=[mug]",
    "env.eval.plots=false",
    "logger=none",
]
GRASP_TRAIN = [
    *GRASP,
    "trainer.progress=false",
    "trainer.check_separable=false",
    "trainer.max_iter=3",
]
BLOCK_MLP = [
    "method.reward_model._target_=salnet.model.nets.BlockMLPReward",
    "+method.reward_model.hidden=[3]",
]


def _grasp_eval(paths):
    return OmegaConf.to_object(
        compose_config(
            "evaluate",
            [*GRASP, "progress=false", "checkpoints=[{}]".format(",".join(map(str, paths)))],
        )
    )


def test_grasp_config_modules_train_checkpoint_and_evaluate(entry, tmp_path):
    """``env=grasp`` takes ``method.reward_model`` / ``method.edge_model`` / ``method.restarts``
    as the gridworld does: a shipped net by name (``blocks`` offered by the env) and a user's
    own import path, stored by target, arguments and state_dict, rebuilt by evaluate.py."""
    train, evaluate = entry
    blocks = [[[1, 2, 3], 0], [list(range(5, 35)), 4]]
    cfg = compose_config(
        "train",
        [
            *GRASP_TRAIN,
            *BLOCK_MLP,
            "method.edge_model._target_=salnet.model.nets.MLPReward",
            "+method.edge_model.hidden=2",
            "method.restarts=2",
        ],
    )
    train.train(OmegaConf.to_object(cfg), tmp_path / "sal")
    saved = json.loads((tmp_path / "sal" / "metrics.json").read_text())
    assert saved["selection"]["criterion"] == "training objective"
    assert saved["selection"]["restarts"] == 2
    payload = read_checkpoint(tmp_path / "sal" / "checkpoint.pt")  # weights_only=True
    assert payload["env"] == "grasp"
    assert payload["reward"] == {
        "type": "module",
        "target": "salnet.model.nets.BlockMLPReward",
        "args": {"hidden": [3], "blocks": blocks},
    }
    assert payload["edge"]["args"] == {"hidden": 2, "in_features": 1}
    # a user's own module by import path (this test file's _Shifted, at module level)
    cfg = compose_config(
        "train",
        [
            *GRASP_TRAIN,
            "method=maxent",
            "method.reward_model._target_=test_module_config._Shifted",
            "+method.reward_model.shift=0.5",
        ],
    )
    train.train(OmegaConf.to_object(cfg), tmp_path / "maxent")
    payload = read_checkpoint(tmp_path / "maxent" / "checkpoint.pt")
    assert payload["reward"]["target"] == "test_module_config._Shifted"
    assert payload["reward"]["args"] == {"shift": 0.5, "in_features": 35}
    evaluate.evaluate(
        _grasp_eval([tmp_path / "sal" / "checkpoint.pt", tmp_path / "maxent" / "checkpoint.pt"]),
        tmp_path / "eval",
    )
    data = json.loads((tmp_path / "eval" / "results.json").read_text())
    assert {r["method"] for r in data["episodes"]} == {"sal", "maxent"}


def test_grasp_config_module_round_trip_is_exact(tmp_path):
    """train_grasp with a config entry, saved and loaded: the rebuilt module gives the trained
    reward and edge weights bit for bit on the training MDP."""
    from salnet.envs.grasp import build_grasp_mdp
    from salnet.experiments.grasp import GraspConfig, GraspEnv, train_grasp, training_scene
    from salnet.model.nets import BlockMLPReward

    scene, grasps = training_scene(
        train_family="mug", train_seed=0, n_points=150, n_orient=8, n_demos=6
    )
    gm, metrics = train_grasp(
        "sal",
        scene,
        grasps,
        max_iter=5,
        check_separable=False,
        reward_model={"_target_": "salnet.model.nets.BlockMLPReward", "hidden": [3]},
        edge_model={"_target_": "salnet.model.nets.MLPReward", "hidden": 2},
    )
    assert isinstance(gm.model.reward, BlockMLPReward) and metrics["iterations"] >= 1
    env = GraspEnv(GraspConfig())
    back = env.load(env.save(tmp_path / "c.pt", gm))
    assert isinstance(back.model.reward, BlockMLPReward)
    mdp = build_grasp_mdp(scene, eig_transform=gm.eig_transform).mdp
    with torch.no_grad():
        assert torch.equal(back.model.reward_of(mdp), gm.model.reward_of(mdp))
        assert torch.equal(back.model.edge_weights_of(mdp), gm.model.edge_weights_of(mdp))
    # an nn.Module given directly is used as it is
    net = BlockMLPReward([([1, 2, 3], 0)], hidden=2, seed=3)
    gm2, _ = train_grasp("logreg", scene, grasps, max_iter=3, reward_model=net)
    assert gm2.model.reward is net


def test_grasp_config_module_errors_at_start_up(entry, tmp_path):
    """An unimportable target fails before any work (no run folder), naming the key; a
    checkpoint whose state_dict does not fit its rebuilt module fails evaluate.py at start-up,
    naming the file and the parameter."""
    train, evaluate = entry
    bad = compose_config("train", [*GRASP_TRAIN, "method.reward_model._target_=nowhere.Net"])
    with pytest.raises(
        ValueError, match=r"method.reward_model._target_: cannot import 'nowhere.Net'"
    ):
        train.train(OmegaConf.to_object(bad), tmp_path / "a")
    assert not (tmp_path / "a").exists()
    cfg = compose_config("train", [*GRASP_TRAIN, *BLOCK_MLP])
    train.train(OmegaConf.to_object(cfg), tmp_path / "t")
    path = tmp_path / "t" / "checkpoint.pt"
    payload = torch.load(path, weights_only=True)
    payload["reward"]["args"]["hidden"] = [4]
    torch.save(payload, tmp_path / "misfit.pt")
    with pytest.raises(
        ValueError, match=r"(?s)misfit.pt'.*parameters do not fit .*size mismatch for reward\."
    ):
        evaluate.evaluate(_grasp_eval([tmp_path / "misfit.pt"]), tmp_path / "e1")
    assert not (tmp_path / "e1").exists()
    payload["reward"]["target"] = "nowhere.Net"
    torch.save(payload, tmp_path / "gone.pt")
    with pytest.raises(ValueError, match=r"gone.pt'.*cannot rebuild its modules .*cannot import"):
        evaluate.evaluate(_grasp_eval([tmp_path / "gone.pt"]), tmp_path / "e2")
    assert not (tmp_path / "e2").exists()
