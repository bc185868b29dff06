"""The Gymnasium plug-in (env=gym) through train.py / evaluate.py, scored by env.step rollouts."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from hydra_helpers import ROOT, compose_config
from omegaconf import OmegaConf

from salnet.experiments.runner import checkpoint_env_overrides

pytest.importorskip("gymnasium")

EVAL = ["logger=none", "env.eval.episodes=400"]
FAST = [*EVAL, "trainer.progress=false"]


def test_frozenlake_trains_evaluates_and_matches_env_step(entry, tmp_path):
    train, evaluate = entry
    cfg = OmegaConf.to_object(
        compose_config(
            "train",
            [
                "env=gym",
                "env.id=FrozenLake-v1",
                "method=maxent",
                "planner=greedy",
                "evaluate_after=true",
                *FAST,
            ],
        )
    )
    metrics = train.train(cfg, tmp_path / "train")
    results = json.loads((tmp_path / "train" / "results.json").read_text())
    r = results["returns"]["maxent"]
    assert abs(r["exact"] - r["rollout_mean"]) <= 4 * r["rollout_stderr"]
    assert metrics["returns"]["maxent"] == r["exact"] > 0.6  # expert: 0.73
    assert results["expert"]["exact"] == pytest.approx(0.7298, abs=1e-3)
    ecfg = OmegaConf.to_object(
        compose_config(
            "evaluate",
            [
                "env=gym",
                "env.id=FrozenLake-v1",
                "planner=greedy",
                *EVAL,
                f"checkpoint={tmp_path / 'train' / 'checkpoint.pt'}",
            ],
        )
    )
    summary = evaluate.evaluate(ecfg, tmp_path / "eval")
    assert summary["returns"] == metrics["returns"]


def test_noisy_recorded_episodes_and_every_planner(entry, tmp_path):
    train, _ = entry
    cfg = OmegaConf.to_object(
        compose_config(
            "train",
            [
                "env=gym",
                "env.id=CliffWalking-v0",
                "env.eval.horizon=60",
                "env.demonstrations=episodes",
                "env.episodes=5",
                "env.epsilon=0.3",
                "method=sal",
                "planner=alpha_expansion",
                "evaluate_after=true",
                *FAST,
            ],
        )
    )
    metrics = train.train(cfg, tmp_path / "t")
    assert metrics["demonstrated_states"] > 10  # noisy episodes were accepted, not rejected
    assert metrics["reward_weights"][0] == -1.0  # the step weight pinned at its true reward


@pytest.mark.parametrize(
    "override, match",
    [
        ("env.id=FrozenLak-v1", "env.id: gymnasium cannot make 'FrozenLak-v1'"),
        ("env.id=CartPole-v1", "env.id: CartPole-v1 is not a tabular environment"),
        ("env.features=pixels", "env.features"),
        ("env.epsilon=2", "env.epsilon"),
        ("+env.fixed_reward.7=0.0", r"env.fixed_reward: index 7 outside \[0, 3\)"),
        ("+env.fixed_reward.a=0.0", "env.fixed_reward: index .a. is not an integer"),
    ],
)
def test_bad_settings_fail_at_start_up(entry, tmp_path, override, match):
    train, _ = entry
    composed = compose_config("train", ["env=gym", override, *FAST])
    with pytest.raises(ValueError, match=match):  # the config itself, or the runner's start-up
        train.train(OmegaConf.to_object(composed), tmp_path / "t")
    assert not (tmp_path / "t" / "checkpoint.pt").exists()


def test_env_without_time_limit_needs_a_horizon(entry, tmp_path):
    train, _ = entry
    cfg = OmegaConf.to_object(compose_config("train", ["env=gym", "env.id=CliffWalking-v0", *FAST]))
    with pytest.raises(ValueError, match="env.eval.horizon: CliffWalking-v0 has no TimeLimit"):
        train.train(cfg, tmp_path / "t")


@pytest.mark.slow
def test_gym_env_as_scripts(tmp_path):
    env = {
        **os.environ,
        "HYDRA_FULL_ERROR": "1",
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }

    def run(*args):
        res = subprocess.run(
            [sys.executable, *args],
            cwd=ROOT,
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
            check=False,
        )
        assert res.returncode == 0, res.stderr[-3000:]
        return res.stdout

    run("train.py", "env=gym", "env.id=FrozenLake-v1", *FAST, f"hydra.run.dir={tmp_path / 't'}")
    out = run(  # no env settings: evaluate.py takes them from the checkpoint
        "evaluate.py",
        *EVAL,
        f"checkpoint={tmp_path / 't' / 'checkpoint.pt'}",
        f"hydra.run.dir={tmp_path / 'e'}",
    )
    assert "evaluate.py: from the checkpoint: env=gym\n" in out
    r = json.loads((tmp_path / "e" / "results.json").read_text())["returns"]["sal"]
    assert abs(r["exact"] - r["rollout_mean"]) <= 4 * r["rollout_stderr"]


def test_a_checkpoint_is_evaluated_only_on_its_own_task(entry, tmp_path):
    """A model learned on FrozenLake 8x8 evaluated with the default (4x4) settings used to be
    scored on the 4x4 map without a word; now the task settings are compared with the ones
    stored in the checkpoint, and the message gives the overrides that match it."""
    train, evaluate = entry
    task = ["env=gym", "env.id=FrozenLake-v1", "+env.make_kwargs.map_name=8x8"]
    cfg = OmegaConf.to_object(
        compose_config("train", [*task, "method=maxent", "planner=greedy", *FAST])
    )
    train.train(cfg, tmp_path / "train")
    ckpt = f"checkpoint={tmp_path / 'train' / 'checkpoint.pt'}"

    def run(overrides, out, settings=EVAL):
        ecfg = OmegaConf.to_object(
            compose_config("evaluate", [*overrides, "planner=greedy", *settings, ckpt])
        )
        return evaluate.evaluate(ecfg, tmp_path / out)

    with pytest.raises(ValueError) as err:
        run(["env=gym", "env.id=FrozenLake-v1"], "wrong_map")
    msg = str(err.value)
    assert "env.make_kwargs: trained with {'map_name': '8x8'}, given {}" in msg
    assert "evaluate it on its own task with ++env.make_kwargs.map_name=8x8," in msg
    assert not (tmp_path / "wrong_map" / "results.json").exists()  # refused before any work
    with pytest.raises(
        ValueError,
        match=r"trained on env=gym, not env=gridworld; evaluate it with env=gym "
        r"\+\+env.make_kwargs.map_name=8x8$",
    ):
        run([], "wrong_env", ["logger=none"])
    # a conflicting extra key is removed by the suggested overrides (Hydra merges mappings)
    with pytest.raises(ValueError) as err:
        run(["env=gym", "+env.make_kwargs.is_slippery=false"], "extra_key")
    assert "with '~env.make_kwargs.is_slippery' ++env.make_kwargs.map_name=8x8," in str(err.value)
    fixed = ["env=gym", "+env.make_kwargs.is_slippery=false", "~env.make_kwargs.is_slippery"]
    run([*fixed, "++env.make_kwargs.map_name=8x8"], "extra_key_fixed")
    # the suggested overrides evaluate it on its own task (8x8: 64 states)
    own = run(["env=gym", "env.id=FrozenLake-v1", "++env.make_kwargs.map_name=8x8"], "own")
    results = json.loads((tmp_path / "own" / "results.json").read_text())
    assert "env_mismatch" not in json.loads((tmp_path / "own" / "evaluation.json").read_text())
    assert own["expert_return"] == results["expert"]["exact"]
    # a deliberate transfer: evaluated, and the difference recorded
    run(["env=gym", "env.id=FrozenLake-v1", "allow_env_mismatch=true"], "transfer")
    record = json.loads((tmp_path / "transfer" / "evaluation.json").read_text())
    assert list(record["env_mismatch"].values()) == [
        ["env.make_kwargs: trained with {'map_name': '8x8'}, given {}"]
    ]
    # with no env setting on the command line, evaluate.py adds the checkpoint's env and task
    path = str(tmp_path / "train" / "checkpoint.pt")
    inferred = checkpoint_env_overrides([f"checkpoint={path}", "planner=greedy"])
    assert inferred == ["env=gym", "++env.make_kwargs.map_name=8x8"]
    assert checkpoint_env_overrides([f"checkpoints=[{path}]"]) == inferred
    inferred_run = run(inferred, "inferred")
    assert inferred_run["expert_return"] == own["expert_return"]
    exact = {k: v["exact"] for k, v in results["returns"].items()}
    again = json.loads((tmp_path / "inferred" / "results.json").read_text())["returns"]
    assert {k: v["exact"] for k, v in again.items()} == exact
    # other env settings apply on top; a task key the user sets stays theirs (and is checked)
    assert checkpoint_env_overrides([f"checkpoint={path}", *EVAL]) == inferred
    for mine in ("++env.make_kwargs.map_name=4x4", "~env.make_kwargs", "env.make_kwargs={}"):
        assert checkpoint_env_overrides([f"checkpoint={path}", mine]) == ["env=gym"], mine
    with pytest.raises(ValueError, match="evaluate it on its own task with"):
        run(checkpoint_env_overrides([ckpt, "++env.make_kwargs.map_name=4x4"]), "mine")
    # nothing is inferred when the user chose the env, an experiment, or gave no single file
    for args in (
        [f"checkpoint={path}", "env=gym"],
        [f"checkpoint={path}", "+env=gym"],
        [f"checkpoint={path}", "experiment=fig2_paper_weights"],
        [f"checkpoint={path},{path}"],
        [f"checkpoint={tmp_path / 'missing.pt'}"],
        ["planner=greedy"],
    ):
        assert checkpoint_env_overrides(args) == [], args


def _api_pipeline(env_id: str, horizon: int | None):
    """The README's API snippet for one environment (its defaults, nothing else)."""
    import gymnasium as gym

    import salnet
    from salnet.envs.gym import from_gymnasium

    env = gym.make(env_id)
    task = from_gymnasium(env)
    expert = salnet.solve(task.mdp, task.reward).policy
    demo = salnet.Demonstration.full(task.mdp, expert)
    model = salnet.learn(task.mdp, demo, fixed_reward=task.pinned_weights())
    H = horizon or task.episode_steps
    plan = salnet.plan_with_model(model, task.mdp, horizon=H)
    return model, task.expected_return(plan.policy, horizon=H)


@pytest.mark.parametrize(
    "env_id, horizon",
    [
        ("FrozenLake-v1", None),
        ("CliffWalking-v0", 60),
        pytest.param("Taxi-v3", None, marks=pytest.mark.slow),
    ],
)
def test_cli_and_api_learn_the_same_weights_and_plans(entry, tmp_path, env_id, horizon):
    """train.py env=gym env.id=X with no other setting and the README's API snippet build one
    task: identical weights, identical plan returns (issue 15: the planner, its discount, the
    features, the step pin and the learning start live in one place)."""
    import torch

    from salnet.experiments.checkpoint import load_checkpoint

    train, _ = entry
    extra = [] if horizon is None else [f"env.eval.horizon={horizon}"]
    cfg = OmegaConf.to_object(
        compose_config(
            "train",
            ["env=gym", f"env.id={env_id}", "evaluate_after=true", *extra, *FAST],
        )
    )
    metrics = train.train(cfg, tmp_path / "t")
    cli = load_checkpoint(tmp_path / "t" / "checkpoint.pt")
    api, api_return = _api_pipeline(env_id, horizon)
    assert torch.equal(cli.theta, api.theta) and torch.equal(cli.lam, api.lam)
    assert torch.equal(cli.learning_start, api.learning_start)
    assert metrics["returns"]["sal"] == api_return


def test_gym_logs_the_same_tensorboard_families_as_the_other_envs(entry, tmp_path):
    """Training: per-iteration train/objective and train/grad_norm (and the weights); evaluation:
    eval/<label>/{exact, rollout_mean, rollout_stderr}, plan/<label>/seconds and a policy image
    per planned model and the expert on grid environments (issue 15, item 6)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    train, _ = entry
    cfg = OmegaConf.to_object(
        compose_config(
            "train",
            [
                "env=gym",
                "env.id=FrozenLake-v1",
                "evaluate_after=true",
                "env.eval.episodes=50",
                "trainer.progress=false",
            ],
        )
    )
    train.train(cfg, tmp_path / "t")
    acc = EventAccumulator(
        str(tmp_path / "t" / "tensorboard"), size_guidance={"images": 0, "scalars": 0}
    )
    acc.Reload()
    scalars, images = set(acc.Tags()["scalars"]), set(acc.Tags()["images"])
    assert len(acc.Scalars("train/objective")) > 2 and "train/grad_norm" in scalars
    for label in ("sal", "expert"):
        assert {f"eval/{label}/exact", f"eval/{label}/rollout_mean"} <= scalars
        assert f"eval/{label}/policy" in images
    assert "plan/sal/seconds" in scalars
