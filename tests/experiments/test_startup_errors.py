"""Start-up errors instead of raw tracebacks (issue 19, item 8): each names its setting."""

from __future__ import annotations

import numpy as np
import pytest

from salnet.envs import gridworld as gw
from salnet.learning import Demonstration, learn


@pytest.mark.parametrize(
    "override, match",
    [
        ("env.expert_discount=0.9999999999", r"env.expert_discount: .*effective horizon.*0.9997"),
        ("env.mu0_scale=1e300", r"mu0_scale: expected 'states' or a positive number up to 1e\+12"),
        ("env.eval.noise_amplitude=-1.0", r"env.eval.noise_amplitude: expected a finite number"),
        ("env.eval.figure_noise_levels=[2.0]", r"env.eval.figure_noise_levels: expected levels"),
        ("logger.subdir=../../escape", r"logger.subdir: expected a folder name inside the run"),
        ("logger.subdir=/tmp/tb", r"logger.subdir: expected a folder name inside the run"),
    ],
)
def test_gridworld_settings_refused_before_training(entry, smoke, tmp_path, override, match):
    train, _ = entry
    with pytest.raises(ValueError, match=match):  # by the config itself, before any work
        train.train(smoke.train_config(override), tmp_path / "t")
    assert not (tmp_path / "t").exists()


def test_gym_make_kwargs_name_the_key(entry, smoke, tmp_path):
    pytest.importorskip("gymnasium")
    train, _ = entry
    cfg = smoke.train_config("env=gym", "++env.make_kwargs.map_name=9x9")
    with pytest.raises(ValueError, match=r"env.make_kwargs: \{'map_name': '9x9'\} rejected"):
        train.train(cfg, tmp_path / "t")
    assert not (tmp_path / "t").exists()


def test_garbage_mesh_names_the_file(tmp_path):
    pytest.importorskip("trimesh")
    from salnet.experiments.grasp import resolve_test_objects

    mesh = tmp_path / "junk.obj"
    mesh.write_text("v 0 0\nf 1 9 12\nthis is not a mesh\n")
    with pytest.raises(ValueError, match=r"env.eval.test_objects: mesh .*junk.obj.* could not be"):
        resolve_test_objects([str(mesh)], name="env.eval.test_objects")


@pytest.fixture(scope="module")
def train_problem():
    layout = gw.load_shipped_map("train")
    mdp = gw.make_gridworld_mdp(layout, discount=0.95, slip=0.05)
    expert = gw.expert_policy(layout, discount=0.95, slip=0.05, true_weights=[1.0, -20.0])
    return mdp, Demonstration.full(mdp, expert)


def test_learn_refuses_a_nan_fixed_reward(train_problem):
    mdp, demo = train_problem
    for method in ("sal", "maxent", "mce_irl"):
        with pytest.raises(ValueError, match=r"fixed_reward\[0\]"):
            learn(mdp, demo, method=method, fixed_reward={0: float("nan")}, max_iter=2)


def test_learn_refuses_degenerate_feature_scales(train_problem):
    mdp, demo = train_problem
    huge = type(mdp).__new__(type(mdp))  # the same MDP with features scaled by 1e150
    huge.__dict__.update(mdp.__dict__)
    huge.features = mdp.features * 1e150
    with pytest.raises(ValueError, match=r"mdp.features: largest magnitude 1e\+150.*rescale"):
        learn(huge, demo, method="maxent", max_iter=2, check_separable=False)


def test_mce_irl_without_prior_or_pin_says_so(train_problem):
    mdp, demo = train_problem
    with pytest.raises(ValueError, match=r"mce_irl with l2=0 and every reward weight free.*l2 > 0"):
        learn(mdp, demo, method="mce_irl", l2=0.0, max_iter=50)
    model = learn(mdp, demo, method="mce_irl", l2=0.0, fixed_reward={0: 1.0}, max_iter=5)
    assert np.isfinite(model.theta.numpy()).all()
