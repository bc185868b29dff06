"""The gridworld plug-in package (issue 17): the task is built once per run and the config
dataclasses refuse bad values when they are built."""

from __future__ import annotations

import pytest

from salnet.envs import gridworld as gw
from salnet.experiments import gridworld as gp
from salnet.experiments.gridworld import GridworldConfig, GridworldEnv, GridworldEvalConfig
from salnet.experiments.schema import LoggerConfig, MethodConfig, TrainerConfig
from salnet.planning import make_planner


def test_a_run_loads_the_map_and_solves_the_expert_once(smoke, tmp_path, monkeypatch):
    calls = {"expert": 0, "load": 0}
    expert, load = gw.expert_policy, gw.load_shipped_map

    def counted_expert(*args, **kwargs):
        calls["expert"] += 1
        return expert(*args, **kwargs)

    def counted_load(*args, **kwargs):
        calls["load"] += 1
        return load(*args, **kwargs)

    monkeypatch.setattr(gw, "expert_policy", counted_expert)
    monkeypatch.setattr(gw, "load_shipped_map", counted_load)
    cfg = smoke.train_config()
    env = GridworldEnv(cfg.env)
    model, metrics = env.train(
        method=cfg.method,
        trainer=cfg.trainer,
        planner=make_planner("alpha_expansion", discount=1.0),
        seed=0,
        out_dir=tmp_path,
    )
    assert calls == {"expert": 1, "load": 1}  # (was 2 and 2: training_policy rebuilt them)
    assert 0.0 <= metrics["train_expert_agreement"] <= 1.0
    # the same numbers as the stand-alone functions, which build their own task
    layout, policy, want_expert, agreement = gp.training_policy(
        model, planner=make_planner("alpha_expansion", discount=1.0)
    )
    assert agreement == metrics["train_expert_agreement"]
    assert (want_expert == env.task.expert).all() and layout.name == env.task.layout.name
    task_policy, _ = gp.task_policy(model, env.task, make_planner("alpha_expansion", discount=1.0))
    assert (policy == task_policy).all()


@pytest.mark.parametrize(
    "build, match",
    [
        (lambda: GridworldConfig(slip=1.5), r"env.slip: expected a probability in \[0, 1\]"),
        (lambda: GridworldConfig(learning_start="nowhere"), "env.learning_start: expected one"),
        (lambda: GridworldConfig(true_weights=[1.0]), "env.true_weights: needs 2 entries"),
        (lambda: GridworldConfig(learning_horizon=0), "env.learning_horizon: expected an integer"),
        (lambda: GridworldEvalConfig(noise_mode="loud"), "env.eval.noise_mode: expected one"),
        (lambda: GridworldEvalConfig(trial_length=60), "env.eval.trial_length"),
        (lambda: GridworldEvalConfig(robust_levels=[2.0]), "levels"),
        (lambda: TrainerConfig(max_iter=0), "trainer.max_iter: expected an integer >= 1"),
        (lambda: MethodConfig(name="svm"), "method.name: expected one of"),
        (lambda: MethodConfig(l2=float("nan")), "method.l2: expected a finite number"),
        (lambda: LoggerConfig(subdir="../up"), "logger.subdir: expected a folder name"),
    ],
)
def test_configs_refuse_bad_values_when_built(build, match):
    with pytest.raises(ValueError, match=match):
        build()


def test_the_map_files_are_checked_by_validate_not_the_config():
    cfg = GridworldConfig(train_map="no/such/map.txt")  # a value: fine until files are read
    with pytest.raises(ValueError, match="env.train_map: 'no/such/map.txt' is neither"):
        GridworldEnv(cfg).validate()
