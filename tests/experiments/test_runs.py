"""Runs that cannot collide or lie (issue 10): unique run folders, refusal of used folders,
atomic outputs with a manifest written last, SIGTERM mid-run, resumable sweeps and identical
numbers from the basic and joblib launchers."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from hydra_helpers import (
    ROOT,
    SCRIPT_ENV,
    SMOKE_EVAL,
    SMOKE_TRAIN,
    compose_config,
    run_script,
)
from omegaconf import OmegaConf

from salnet.experiments.gridworld import model_from_weights
from salnet.experiments.registry import ExperimentEnv, register_env
from salnet.experiments.runs import (
    atomic_path,
    config_hash,
    finished_with_hash,
    read_manifest,
)

TINY, TINY_EVAL = SMOKE_TRAIN, SMOKE_EVAL


def _popen(*args: str, cwd: Path = ROOT) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, *args],
        cwd=cwd,
        env=SCRIPT_ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _run(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return run_script(*args, cwd=cwd, check=True)


def _strip(records):
    return [{k: v for k, v in r.items() if k != "plan_seconds"} for r in records]


def test_atomic_path_leaves_the_old_file_on_failure(tmp_path):
    target = tmp_path / "a.json"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("crash")
    assert target.read_text() == "old" and list(tmp_path.iterdir()) == [target]


def test_used_run_dir_is_refused_unless_overwrite(entry, tmp_path):
    train, _ = entry
    cfg = OmegaConf.to_object(compose_config("train", TINY))
    train.train(cfg, tmp_path)
    first = read_manifest(tmp_path)
    assert first["status"] == "finished" and "checkpoint.pt" in first["outputs"]
    assert first["config_hash"] == config_hash(
        OmegaConf.to_container(compose_config("train", TINY), resolve=True)
    )
    with pytest.raises(FileExistsError, match="already holds outputs.*overwrite=true"):
        train.train(cfg, tmp_path)
    cfg = OmegaConf.to_object(compose_config("train", [*TINY, "overwrite=true", "method=maxent"]))
    train.train(cfg, tmp_path)
    again = read_manifest(tmp_path)
    assert again["status"] == "finished" and again["config_hash"] != first["config_hash"]
    assert json.loads((tmp_path / "metrics.json").read_text())["method"] == "maxent"
    # resume: the same config is skipped (returns the stored summary), another one is refused
    stamp = (tmp_path / "checkpoint.pt").stat().st_mtime_ns
    cfg = OmegaConf.to_object(compose_config("train", [*TINY, "resume=true", "method=maxent"]))
    assert train.train(cfg, tmp_path)["method"] == "maxent"
    assert (tmp_path / "checkpoint.pt").stat().st_mtime_ns == stamp
    cfg = OmegaConf.to_object(compose_config("train", [*TINY, "resume=true", "method=sal"]))
    with pytest.raises(FileExistsError, match="finished run of another config"):
        train.train(cfg, tmp_path)


@pytest.mark.slow
def test_two_runs_started_together_keep_both_models(tmp_path):
    """The default run folder (microseconds + a per-process id) cannot be shared."""
    procs = [_popen(str(ROOT / "train.py"), *TINY, cwd=tmp_path) for _ in range(2)]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err[-3000:]
    runs = sorted((tmp_path / "outputs" / "train").iterdir())
    assert len(runs) == 2
    for run in runs:
        assert read_manifest(run)["status"] == "finished" and (run / "checkpoint.pt").is_file()


def _terminate_when_running(proc: subprocess.Popen, run_dir: Path, delay: float) -> dict:
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            m = read_manifest(run_dir)
        except ValueError:  # being replaced right now
            m = None
        if m is not None and m["status"] == "running":
            time.sleep(delay)
            proc.send_signal(signal.SIGTERM)
            break
        time.sleep(0.05)
    proc.communicate(timeout=120)
    assert proc.returncode != 0
    return read_manifest(run_dir)


@pytest.mark.slow
def test_sigterm_mid_training_and_mid_evaluation_leaves_no_complete_looking_folder(tmp_path):
    # learning with the planning objective (finite horizon 50) takes seconds per fit
    run = tmp_path / "train"
    proc = _popen(
        "train.py",
        "trainer.progress=false",
        "logger=none",
        "env.learning_horizon=50",
        "env.learning_discount=1.0",
        f"hydra.run.dir={run}",
    )
    m = _terminate_when_running(proc, run, 0.5)
    assert m["status"] == "failed" and "Terminated" in m["error"]
    assert not (run / "checkpoint.pt").exists() and not (run / "metrics.json").exists()
    assert not finished_with_hash(run, m["config_hash"])
    run = tmp_path / "eval"
    proc = _popen(
        "evaluate.py", "weights=sal_paper", "logger=none", "progress=false", f"hydra.run.dir={run}"
    )  # the full Fig. 2 protocol: minutes
    m = _terminate_when_running(proc, run, 1.0)
    assert m["status"] == "failed" and "Terminated" in m["error"]
    assert not (run / "results.json").exists()


@pytest.mark.slow
def test_resumed_sweep_reproduces_the_uninterrupted_one_and_launchers_agree(tmp_path):
    """basic launcher (A) vs joblib (C): identical numbers (threads pinned for torch, numpy and
    scipy); sweep B interrupted in its second job, then resumed: job 0 is skipped, job 1 re-runs
    and B equals A."""
    common = ["-m", "method=sal,maxent", "evaluate_after=true", *TINY, *TINY_EVAL]
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    _run("train.py", *common, f"hydra.sweep.dir={a}")
    _run(
        "train.py",
        *common,
        "hydra/launcher=joblib",
        "hydra.launcher.n_jobs=2",
        f"hydra.sweep.dir={c}",
    )
    _run("train.py", *common, f"hydra.sweep.dir={b}")
    # as if killed before the end: the manifest still says running, results.json not yet there
    m = read_manifest(b / "1_maxent")
    (b / "1_maxent" / "manifest.json").write_text(json.dumps({**m, "status": "running"}))
    (b / "1_maxent" / "results.json").unlink()
    stamp = (b / "0_sal" / "checkpoint.pt").stat().st_mtime_ns
    _run("train.py", *common, "resume=true", f"hydra.sweep.dir={b}")
    assert (b / "0_sal" / "checkpoint.pt").stat().st_mtime_ns == stamp  # skipped
    for job in ("0_sal", "1_maxent"):
        ref = json.loads((a / job / "results.json").read_text())["records"]
        for other in (b, c):
            assert read_manifest(other / job)["status"] == "finished"
            assert _strip(
                json.loads((other / job / "results.json").read_text())["records"]
            ) == _strip(ref)
            assert (
                json.loads((other / job / "metrics.json").read_text())["reward_weights"]
                == json.loads((a / job / "metrics.json").read_text())["reward_weights"]
            )


@pytest.mark.parametrize(
    "override, match",
    [
        (
            "+planner.options.backend=bogus",
            r"planner \(planner.name='default' \(the env's 'alpha_expansion'\).*backend",
        ),
        ("planner=icm", None),
        ("env.true_weights=[1.0,nan]", r"env.true_weights\[1\]: expected a finite number"),
        ("env.fixed_goal_weight=nan", r"env.fixed_goal_weight: expected a finite number"),
        ("env.true_weights=[1.0]", "env.true_weights: needs 2 entries"),
        (
            "env.eval.maps=[test1,nosuchmap]",
            r"env.eval.maps: 'nosuchmap' is neither a shipped map \['test1', 'test2', 'train'\]",
        ),
        ("env.train_map=trian", r"env.train_map: 'trian' is neither a shipped map"),
        ("env.eval.trial_length=60", "trial_length"),
        ("method.policy_set=most", "method.policy_set: expected one of"),
        ("trainer.max_iter=0", "trainer.max_iter: expected an integer >= 1"),
        ("logger.name=wandb", "logger.name: expected one of"),
        ("seed=-1", "seed: expected an integer >= 0"),
    ],
)
def test_every_setting_is_validated_before_training(entry, tmp_path, override, match):
    train, _ = entry
    composed = compose_config("train", [*TINY, override])
    if match is None:  # a valid option: runs
        train.train(OmegaConf.to_object(composed), tmp_path / "ok")
        return
    with pytest.raises(ValueError, match=match):  # the config itself, or the runner's start-up
        train.train(OmegaConf.to_object(composed), tmp_path / "t")
    assert not (tmp_path / "t").exists()  # nothing was started


@dataclass
class _DivergingConfig:
    name: str = "diverging"
    eval: dict = field(default_factory=dict)


@register_env(store_config=True)
class _DivergingEnv(ExperimentEnv):
    """A plug-in whose fit ends in non-finite weights (whatever the learner: the runner's check)."""

    name = "diverging"
    Config = _DivergingConfig

    def train(self, *, method, trainer, planner, seed, out_dir, writer=None):
        model = model_from_weights([float("nan"), 1.0], method=method.name)
        return model, {}

    def evaluate(self, models, *, planner, seed, out_dir, writer=None, progress=True):
        raise AssertionError("never evaluated: the fit diverges")


def test_divergence_names_the_setting(entry, tmp_path):
    train, _ = entry
    cfg = OmegaConf.to_object(compose_config("train", [*TINY, "env=diverging", "method.l2=1e300"]))
    with pytest.raises(ValueError, match=r"training diverged .*likely setting: method.l2=1e\+300"):
        train.train(cfg, tmp_path)
    m = read_manifest(tmp_path)
    assert m["status"] == "failed" and "diverged" in m["error"]
    assert not (tmp_path / "checkpoint.pt").exists()


def test_wrong_length_weights_say_how_many_entries(entry, tmp_path):
    _, evaluate = entry
    cfg = OmegaConf.to_object(compose_config("evaluate", ["weights.reward=[1.0]", "logger=none"]))
    with pytest.raises(ValueError, match=r"weights.reward: needs 2 entries \(goal, bad\), got 1"):
        evaluate.evaluate(cfg, tmp_path / "e")
    assert not (tmp_path / "e").exists()


def test_write_csv_columns_missing_values_and_empty(tmp_path):
    """The one CSV writer of the experiments (grasp results, compare tables)."""
    import csv

    from salnet.experiments.runs import write_csv

    rows = [{"a": 1, "b": 2.5}, {"a": 3, "c": "x"}]
    path = write_csv(tmp_path / "t.csv", rows)
    with path.open() as fh:
        assert list(csv.reader(fh)) == [["a", "b"], ["1", "2.5"], ["3", ""]]
    write_csv(tmp_path / "f.csv", rows, ["c", "a"])
    with (tmp_path / "f.csv").open() as fh:
        assert list(csv.reader(fh)) == [["c", "a"], ["", "1"], ["x", "3"]]
    write_csv(tmp_path / "e.csv", [])
    assert (tmp_path / "e.csv").read_text() == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["e.csv", "f.csv", "t.csv"]
