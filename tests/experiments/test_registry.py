"""One experiment interface: a toy env registered from a test runs through train.py and
evaluate.py (in-process and as scripts) without any edit to salnet, conf/ or the scripts."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import toy_env  # noqa: F401 - registers env=toy
from hydra_helpers import ROOT, compose_config
from omegaconf import OmegaConf

from salnet.experiments.registry import ENVS, ExperimentEnv, get_env, register_env

HERE = Path(__file__).resolve().parent


def _walk_right_return(n: int, horizon: int) -> float:
    """Hand-solved: walking right from a uniform start, reward 1 per step spent at the right
    end (exact_expected_return sums the horizon undiscounted): from s0 it is there from step
    n - 1 - s0 on."""
    return sum(horizon - (n - 1 - s0) for s0 in range(n)) / n


def test_toy_env_through_train_and_evaluate_in_process(entry, tmp_path):
    train, evaluate = entry
    assert ENVS["toy"].__module__ == "toy_env"
    cfg = OmegaConf.to_object(
        compose_config(
            "train",
            [
                "env=toy",
                "method=maxent",
                "planner=greedy",
                "logger=none",
                "trainer.max_iter=50",
                "evaluate_after=true",
            ],
        )
    )
    metrics = train.train(cfg, tmp_path / "train")
    assert metrics["reward_weights"][0] > 0  # the right end is rewarding
    assert metrics["returns"]["maxent"] == pytest.approx(_walk_right_return(4, 6), rel=1e-12)
    ecfg = OmegaConf.to_object(
        compose_config(
            "evaluate",
            [
                "env=toy",
                "planner=greedy",
                "logger=none",
                f"checkpoint={tmp_path / 'train' / 'checkpoint.pt'}",
            ],
        )
    )
    summary = evaluate.evaluate(ecfg, tmp_path / "eval")
    assert summary["returns"] == metrics["returns"]
    manifest = json.loads((tmp_path / "eval" / "manifest.json").read_text())
    assert manifest["status"] == "finished" and "results.json" in manifest["outputs"]


def test_toy_env_settings_are_validated_by_the_plugin(entry, tmp_path):
    train, _ = entry
    cfg = OmegaConf.to_object(compose_config("train", ["env=toy", "env.num_states=1"]))
    with pytest.raises(ValueError, match="env.num_states"):
        train.train(cfg, tmp_path / "t")


@pytest.mark.slow
def test_toy_env_as_scripts(tmp_path):
    env = {
        **os.environ,
        "SALNET_PLUGINS": "toy_env",
        "HYDRA_FULL_ERROR": "1",
        "PYTHONPATH": os.pathsep.join([str(HERE), str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }

    def run(*args):
        res = subprocess.run(
            [sys.executable, *args],
            cwd=ROOT,
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
        )
        assert res.returncode == 0, res.stderr[-3000:]
        return res

    run("train.py", "env=toy", "method=sal", "logger=none", f"hydra.run.dir={tmp_path / 't'}")
    res = run(
        "evaluate.py",
        "env=toy",
        "logger=none",
        f"checkpoint={tmp_path / 't' / 'checkpoint.pt'}",
        f"hydra.run.dir={tmp_path / 'e'}",
    )
    assert f"outputs in {tmp_path / 'e'}" in res.stdout
    returns = json.loads((tmp_path / "e" / "results.json").read_text())["returns"]
    assert returns["sal"] == pytest.approx(_walk_right_return(4, 6), rel=1e-12)


def test_registry_errors():
    with pytest.raises(ValueError, match="env.name: expected one of .*'gridworld'.*got 'nope'"):
        get_env(type("C", (), {"name": "nope"})())
    with pytest.raises(TypeError, match="ExperimentEnv subclass"):
        register_env(dict)

    class Nameless(ExperimentEnv):
        pass

    with pytest.raises(ValueError, match="name is empty"):
        register_env(Nameless)
    assert _walk_right_return(3, 2) == 1.0  # (0 + 1 + 2) / 3


@pytest.mark.parametrize("script", ["train.py", "evaluate.py"])
def test_entry_scripts_are_thin_and_env_agnostic(script):
    import ast

    tree = ast.parse((ROOT / script).read_text())
    imports = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    imports |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert not imports & {"train", "evaluate"}  # neither imports the other
    docstring = tree.body[0].value  # the module docstring may name the envs; code may not
    strings = {
        n.value
        for n in ast.walk(tree)
        if isinstance(n, ast.Constant) and isinstance(n.value, str) and n is not docstring
    }
    assert not any(env in s for s in strings for env in ("gridworld", "grasp"))
    assert len((ROOT / script).read_text().splitlines()) <= 45
