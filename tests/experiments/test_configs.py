"""Every config group composes, converts to its dataclass and builds its object once; unknown
keys and wrong types fail at composition time."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from salnet.experiments.gridworld import GridworldConfig
from salnet.experiments.registry import ENVS
from salnet.experiments.runner import build_planner, check_config
from salnet.experiments.schema import (
    EvaluateConfig,
    TrainConfig,
    register_configs,
)
from salnet.learning import LEARNERS
from salnet.planning import PLANNERS
from salnet.planning.planners import Planner

CONF = Path(__file__).resolve().parents[2] / "conf"
register_configs()


def options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONF / group).glob("*.yaml"))


@pytest.fixture(autouse=True)
def _clear_hydra():
    GlobalHydra.instance().clear()
    yield
    GlobalHydra.instance().clear()


def compose_train(*overrides: str):
    with initialize(config_path="../../conf", version_base="1.3"):
        return compose(config_name="train", overrides=list(overrides))


def compose_evaluate(*overrides: str):
    with initialize(config_path="../../conf", version_base="1.3"):
        return compose(config_name="evaluate", overrides=list(overrides))


def build(cfg: TrainConfig | EvaluateConfig) -> None:
    """Instantiates what each group configures: the start-up validation of the runner (env
    plug-in, method, trainer, every value) and the planner, built and tried."""
    env = check_config(cfg)
    assert type(env) is ENVS[cfg.env.name]
    assert isinstance(build_planner(env, cfg), Planner)
    assert cfg.logger.name in ("tensorboard", "none")
    if isinstance(cfg, TrainConfig):
        assert cfg.method.name in LEARNERS and cfg.trainer.max_iter >= 1
    elif cfg.weights.reward is not None:
        (model,) = env.untrained_models(cfg.weights).values()
        assert model.theta.shape == (2,)


@pytest.mark.parametrize(
    "group, option",
    [
        (g, o)
        for g in ("env", "method", "planner", "trainer", "logger")
        for o in options(g)
        if not (g == "env" and o == "grasp")
    ],
)
def test_train_groups_compose_and_build(group, option):
    cfg = OmegaConf.to_object(compose_train(f"{group}={option}"))
    assert isinstance(cfg, TrainConfig)
    assert getattr(cfg, group).name == option
    build(cfg)


def test_grasp_env_composes_and_builds():
    cfg = OmegaConf.to_object(compose_train("env=grasp", "method=amn"))
    assert cfg.env.name == "grasp" and cfg.env.eval.methods == ["sal", "maxent", "amn", "logreg"]
    build(cfg)


def test_every_library_planner_has_a_schema_with_the_class_defaults():
    for name in PLANNERS:
        cfg = OmegaConf.to_object(compose_train(f"planner={name}_schema"))
        assert cfg.planner.name == name
        build(cfg)
    cfg = OmegaConf.to_object(compose_train())
    assert cfg.planner.name == "default" and cfg.planner.options == {}
    env = check_config(cfg)
    planner = env.make_planner(cfg.planner)  # the gridworld's: Algorithm 2, class defaults
    assert type(planner).__name__ == "AlphaExpansionPlanner" and planner.discount == 1.0
    assert (planner.backend, planner.max_cycles) == ("pymaxflow", 100)


def test_gym_defaults_plan_like_the_api():
    """env=gym: planner=default is salnet.planning.DEFAULT_PLANNER with the MDP's own discount,
    as plan_with_model / make_planner; an explicit planner keeps the MDP's discount too."""
    pytest.importorskip("gymnasium")
    from salnet.planning import DEFAULT_PLANNER, PLANNERS

    cfg = OmegaConf.to_object(compose_train("env=gym"))
    planner = ENVS["gym"](cfg.env).make_planner(cfg.planner)
    assert isinstance(planner, PLANNERS[DEFAULT_PLANNER]) and planner.discount is None
    cfg = OmegaConf.to_object(compose_train("env=gym", "planner=alpha_expansion"))
    assert ENVS["gym"](cfg.env).make_planner(cfg.planner).discount is None
    cfg = OmegaConf.to_object(compose_train("env=gym", "planner=greedy", "planner.discount=1"))
    assert ENVS["gym"](cfg.env).make_planner(cfg.planner).discount == 1.0


@pytest.mark.parametrize("option", options("weights"))
def test_weights_group(option):
    cfg = compose_evaluate(f"weights={option}", "checkpoint=x.pt")
    typed = OmegaConf.to_object(cfg)
    assert isinstance(typed, EvaluateConfig)
    build(typed)


@pytest.mark.parametrize("option", [o for o in options("experiment") if o != "fig2_paper_weights"])
def test_train_experiments(option):
    cfg = compose_train(f"experiment={option}")
    typed = OmegaConf.to_object(cfg)
    assert typed.evaluate_after and "fig2" in typed.tags and typed.env.name == "gridworld"
    build(typed)


def test_fig2_paper_protocol_frees_the_goal_weight():
    typed = OmegaConf.to_object(compose_train("experiment=fig2_paper_protocol", "method=maxent"))
    assert typed.method.name == "maxent" and typed.env.fixed_goal_weight is None
    assert typed.env.eval.noise_draws == 1


def test_evaluate_experiment_and_paper_weights():
    typed = OmegaConf.to_object(
        compose_evaluate("experiment=fig2_paper_weights", "weights=sal_paper", "checkpoint=null")
    )
    assert typed.weights.reward == [1.2, -18.0] and typed.weights.edge == [0.28]
    build(typed)


def test_defaults_match_the_paper_and_live_in_the_dataclasses():
    cfg = OmegaConf.to_object(compose_train())
    assert isinstance(cfg.env, GridworldConfig) and cfg.env == GridworldConfig()
    assert cfg.env.slip == 0.05 and cfg.env.true_weights == [1.0, -20.0]
    assert cfg.planner.name == "default" and cfg.planner.discount is None
    planner = ENVS["gridworld"](cfg.env).make_planner(cfg.planner)  # the paper's Algorithm 2
    assert type(planner).__name__ == "AlphaExpansionPlanner" and planner.discount == 1.0
    assert cfg.env.eval.num_trials == 100_000 and cfg.env.eval.trial_length == 50
    assert cfg.env.eval.plan_horizon == 50 and cfg.env.eval.noise_amplitude == 0.2
    assert np.allclose(cfg.env.eval.noise_levels, np.linspace(0, 1, 11))


@pytest.mark.parametrize(
    "override",
    [
        "env.bogus=1",
        "method.l2x=0.1",
        "env.eval.colour=red",
        "bogus=1",
        "method.fixed_goal_weight=1",
    ],
)
def test_unknown_key_fails(override):
    with pytest.raises(ConfigCompositionException, match="not in|Could not override"):
        compose_train(override)


@pytest.mark.parametrize(
    "override",
    ["trainer.max_iter=abc", "method.l2=big", "env.eval.noise_draws=[1,2]", "evaluate_after=maybe"],
)
def test_wrong_type_fails(override):
    with pytest.raises(ConfigCompositionException):
        compose_train(override)


@pytest.mark.parametrize(
    "text, match",
    [
        ("defaults: [gridworld_schema, _self_]\nbogus: 1\n", "bogus"),
        ("defaults: [gridworld_schema, _self_]\nslip: very\n", "slip"),
    ],
)
def test_bad_group_file_fails(tmp_path, text, match):
    conf = tmp_path / "conf"
    shutil.copytree(CONF, conf)
    (conf / "env" / "broken.yaml").write_text(text)
    with (
        initialize_config_dir(config_dir=str(conf), version_base="1.3"),
        pytest.raises(ConfigCompositionException, match=match),
    ):
        compose(config_name="train", overrides=["env=broken"])


def test_gridworld_evaluation_needs_a_model():
    cfg = OmegaConf.to_object(compose_evaluate())
    env = check_config(cfg)
    with pytest.raises(ValueError, match="checkpoint=PATH"):
        env.untrained_models(cfg.weights)


def test_method_and_trainer_groups_map_onto_the_learner_options_key_for_key():
    # issue 17: one mapping from the config to the learner for every plug-in; a config field
    # the learner does not know would be refused by LearnOptions.from_mapping, not dropped.
    import dataclasses

    from salnet.experiments.schema import (
        NOT_LEARN_SETTINGS,
        MethodConfig,
        TrainerConfig,
        learn_settings,
    )
    from salnet.learning.options import LearnOptions

    method = MethodConfig(name="amn", l2=0.3, policy_set="all", restarts=2)
    trainer = TrainerConfig(max_iter=9, tol_grad=1e-4, tol_change=1e-8, check_separable=False)
    settings = learn_settings(method, trainer)
    fields = {f.name for f in dataclasses.fields(MethodConfig)} | {
        f.name for f in dataclasses.fields(TrainerConfig)
    }
    skipped = set(NOT_LEARN_SETTINGS["method"]) | set(NOT_LEARN_SETTINGS["trainer"])
    assert set(settings) == (fields - skipped) | {"method"}
    opts = LearnOptions.from_mapping(settings)
    assert (opts.method, opts.prior.l2, opts.neighbourhood.policy_set) == ("amn", 0.3, "all")
    assert (opts.optimizer.max_iter, opts.optimizer.tol_grad, opts.optimizer.restarts) == (
        9,
        1e-4,
        2,
    )
    assert opts.optimizer.tol_change == 1e-8 and opts.optimizer.check_separable is False
    with pytest.raises(ValueError, match="not a learn setting"):
        LearnOptions.from_mapping({**settings, "momentum": 0.9})
