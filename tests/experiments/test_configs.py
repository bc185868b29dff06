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

from salnet.envs.gridworld import make_gridworld_mdp
from salnet.experiments.gridworld import ALL_METHODS, model_from_weights, resolve_map
from salnet.experiments.schema import (
    EvaluateConfig,
    TrainConfig,
    register_configs,
)
from salnet.planning.planners import Planner, make_planner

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
    """Instantiates what each group configures."""
    env = cfg.env
    layout = resolve_map(env.train_map)
    mdp = make_gridworld_mdp(layout, discount=env.learning_discount, slip=env.slip,
                             start=env.learning_start, horizon=env.learning_horizon)
    assert mdp.num_states == layout.num_states
    p = cfg.planner
    assert isinstance(make_planner(p.name, discount=p.discount, **p.options), Planner)
    assert p.horizon >= cfg.eval.trial_length
    for m in cfg.eval.maps:
        resolve_map(m)
    assert all(0 <= x <= 1 for x in cfg.eval.noise_levels)
    assert cfg.logger.name in ("tensorboard", "none")
    if isinstance(cfg, TrainConfig):
        assert cfg.method.name in ALL_METHODS
        assert cfg.trainer.max_iter >= 1
    elif cfg.weights.reward is not None:
        model = model_from_weights(cfg.weights.reward, cfg.weights.edge)
        assert model.theta.shape == (2,)


@pytest.mark.parametrize(
    "group, option",
    [(g, o) for g in ("env", "method", "planner", "trainer", "logger", "eval") for o in options(g)],
)
def test_train_groups_compose_and_build(group, option):
    cfg = OmegaConf.to_object(compose_train(f"{group}={option}"))
    assert isinstance(cfg, TrainConfig)
    if group != "eval":
        assert getattr(cfg, group).name == option
    build(cfg)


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
    assert typed.evaluate_after and "fig2" in typed.tags
    build(typed)


def test_fig2_paper_protocol_frees_the_goal_weight():
    typed = OmegaConf.to_object(compose_train("experiment=fig2_paper_protocol", "method=maxent"))
    assert typed.method.name == "maxent" and typed.method.fixed_goal_weight is None
    assert typed.eval.noise_draws == 1


def test_evaluate_experiment_and_paper_weights():
    typed = OmegaConf.to_object(
        compose_evaluate("experiment=fig2_paper_weights", "weights=sal_paper", "checkpoint=null")
    )
    assert typed.weights.reward == [1.2, -18.0] and typed.weights.edge == [0.28]
    build(typed)


def test_defaults_match_the_paper():
    cfg = OmegaConf.to_object(compose_train())
    assert cfg.env.slip == 0.05 and cfg.env.true_weights == [1.0, -20.0]
    assert cfg.planner.name == "alpha_expansion" and cfg.planner.discount == 1.0
    assert cfg.eval.num_trials == 100_000 and cfg.eval.trial_length == 50
    assert cfg.eval.noise.amplitude == 0.2
    assert np.allclose(cfg.eval.noise_levels, np.linspace(0, 1, 11))


@pytest.mark.parametrize(
    "override", ["env.bogus=1", "method.l2x=0.1", "eval.noise.colour=red", "bogus=1"]
)
def test_unknown_key_fails(override):
    with pytest.raises(ConfigCompositionException, match="not in|Could not override"):
        compose_train(override)


@pytest.mark.parametrize(
    "override", ["trainer.max_iter=abc", "method.l2=big", "eval.noise_draws=[1,2]",
                 "evaluate_after=maybe"]
)
def test_wrong_type_fails(override):
    with pytest.raises(ConfigCompositionException):
        compose_train(override)


@pytest.mark.parametrize(
    "text, match",
    [("name: gridworld\nbogus: 1\n", "bogus"), ("name: gridworld\nslip: very\n", "slip")],
)
def test_bad_group_file_fails(tmp_path, text, match):
    conf = tmp_path / "conf"
    shutil.copytree(CONF, conf)
    (conf / "env" / "broken.yaml").write_text(text)
    with initialize_config_dir(config_dir=str(conf), version_base="1.3"), \
            pytest.raises(ConfigCompositionException, match=match):
        compose(config_name="train", overrides=["env=broken"])


def test_checkpoint_is_required():
    cfg = compose_evaluate()
    assert OmegaConf.is_missing(cfg, "checkpoint")
