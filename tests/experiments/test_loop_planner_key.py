"""``method.loop_planner`` (issue 18 item 1): the planned policy sets' loop planner options
reach :func:`salnet.learn` from train.py for the gridworld; bad values are start-up errors
naming the key."""

from __future__ import annotations

import pytest
from hydra_helpers import compose_config
from omegaconf import OmegaConf

import salnet.api
from salnet.experiments.schema import MethodConfig, TrainerConfig, learn_settings

TINY = ["trainer.max_iter=3", "trainer.check_separable=false", "trainer.progress=false"]
FAST = [
    "method.policy_set=one_state+planned",
    "+method.loop_planner.ascent=batched",
    "+method.loop_planner.starts=[init]",
]


def test_the_loop_planner_options_reach_the_learner(entry, tmp_path, monkeypatch):
    train, _ = entry
    seen: list[dict] = []
    real = salnet.api.default_loop_planner

    def spy(**kwargs):
        seen.append(kwargs)
        return real(**kwargs)

    monkeypatch.setattr(salnet.api, "default_loop_planner", spy)
    cfg = OmegaConf.to_object(compose_config("train", [*FAST, *TINY, "logger=none"]))
    assert cfg.method.loop_planner == {"ascent": "batched", "starts": ["init"]}
    train.train(cfg, tmp_path / "fast")
    assert seen == [{"ascent": "batched", "starts": ["init"]}]
    # passed by each plug-in itself (a salnet.learn keyword, not a LearnOptions field)
    assert "loop_planner" not in learn_settings(MethodConfig(), TrainerConfig())
    plain = OmegaConf.to_object(compose_config("train", [*FAST[:1], *TINY, "logger=none"]))
    train.train(plain, tmp_path / "plain")
    assert seen[1:] == [{}]


def test_bad_loop_planner_options_are_start_up_errors():
    with pytest.raises(ValueError, match=r"method.loop_planner: .* method.policy_set=one_state$"):
        MethodConfig(loop_planner={"ascent": "batched"})
    with pytest.raises(ValueError, match="method.loop_planner: .*unexpected keyword.*ascnt"):
        MethodConfig(policy_set="planned", loop_planner={"ascnt": "batched"})
    with pytest.raises(ValueError, match="method.loop_planner: ascent"):
        MethodConfig(policy_set="planned", loop_planner={"ascent": "fast"})
    with pytest.raises(ValueError, match="method.loop_planner: starts"):
        MethodConfig(policy_set="planned", loop_planner={"starts": ["nowhere"]})
