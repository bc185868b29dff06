"""evaluate.py's check that a checkpoint is evaluated on its own task (and the overrides it
prints parse back, through the shell and Hydra's parser, to the stored values)."""

from __future__ import annotations

import dataclasses
import logging
import shlex

import pytest
from hydra.core.override_parser.overrides_parser import OverridesParser

from salnet.experiments.checkpoint import save_checkpoint
from salnet.experiments.gridworld import GridworldConfig, model_from_weights
from salnet.experiments.gym import GymConfig
from salnet.experiments.runner import check_checkpoint_tasks, hydra_override, overrides_to_match

VALUES = [
    "10",
    "1.5",
    "True",
    "NULL",
    "inf",
    "nan",
    "8x8",
    "a b",
    "it's",
    "a\\b",
    "",
    "FrozenLake-v1",
    10,
    1e-05,
    -0.0,
    None,
    True,
    [1, "x", None],
    {"map_name": "8x8", "is_slippery": False},
]


@pytest.mark.parametrize("value", VALUES, ids=repr)
def test_override_reads_back_through_the_shell_and_hydra(value):
    (token,) = shlex.split(hydra_override("env.k", value))
    back = OverridesParser.create().parse_override(token).value()
    assert back == value and type(back) is type(value)


def test_overrides_to_match_a_mapping_add_change_and_remove_keys():
    got = overrides_to_match("env.m", {"a": 1, "b": "x"}, {"b": "y", "c": True})
    assert got == ["'~env.m.c'", "++env.m.a=1", "++env.m.b=x"]
    assert overrides_to_match("env.id", "Taxi-v3", "FrozenLake-v1") == ["env.id=Taxi-v3"]
    assert overrides_to_match("env.m", {"a": 1}, {"a": 1}) == []


def gym_checkpoint(path, **settings):
    cfg = dataclasses.asdict(GymConfig(**settings))
    return save_checkpoint(path, model_from_weights([1.0, -2.0]), env="gym", config={"env": cfg})


def test_checkpoints_of_different_tasks_are_named_and_need_separate_runs(tmp_path):
    a = gym_checkpoint(tmp_path / "a.pt", make_kwargs={"map_name": "8x8"})
    b = gym_checkpoint(tmp_path / "b.pt")
    here = GymConfig()
    assert check_checkpoint_tasks([b], here) == {}
    with pytest.raises(ValueError) as err:
        check_checkpoint_tasks([a, b], here)
    assert "a.pt' was trained on another task" in str(err.value)
    assert "evaluate them in separate runs" in str(err.value)
    found = check_checkpoint_tasks([a, b], here, allow_mismatch=True)
    assert found == {str(a): ["env.make_kwargs: trained with {'map_name': '8x8'}, given {}"]}
    # settings outside task_keys (how it was trained, how it is evaluated) never matter
    c = gym_checkpoint(tmp_path / "c.pt", demonstrations="episodes", epsilon=0.3)
    assert check_checkpoint_tasks([c], GymConfig(discount=0.9)) == {}


def test_a_checkpoint_without_its_run_config_is_flagged(tmp_path, caplog):
    bare = save_checkpoint(tmp_path / "bare.pt", model_from_weights([1.0, -2.0]), env="gym")
    with caplog.at_level(logging.WARNING, logger="salnet.experiments.runner"):
        assert check_checkpoint_tasks([bare], GymConfig()) == {}
    assert "has no stored run config" in caplog.text and "env.make_kwargs" in caplog.text
    with pytest.raises(ValueError, match="and the env.\\* settings it was trained with"):
        check_checkpoint_tasks([bare], GridworldConfig())
