"""Smoke runs of train.py / evaluate.py (in-process on composed configs and as subprocesses),
checkpoints, common random numbers and the comparison of a Hydra multirun."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra_helpers import ROOT, compose_config, run_script
from omegaconf import OmegaConf

from salnet.experiments import (
    evaluate_gridworld,
    load_checkpoint,
    model_from_weights,
    save_checkpoint,
)
from salnet.experiments.compare import compare

TINY_TRAIN = ["trainer.max_iter=2", "trainer.check_separable=false", "trainer.progress=false"]
TINY_EVAL = [
    "env.eval.noise_levels=[0.0,0.5]",
    "env.eval.noise_draws=2",
    "env.eval.num_trials=400",
    "env.eval.maps=[test1]",
    "env.eval.figure_noise_levels=[0.5]",
]


def _run(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return run_script(*args, timeout=timeout)


def _check_results(run_dir: Path, method: str, n_records: int) -> list[dict]:
    data = json.loads((run_dir / "results.json").read_text())
    recs = data["records"]
    assert len(recs) == n_records and {r["method"] for r in recs} == {method}
    for r in recs:
        # 50 steps of reward in [-20, 1] per step
        assert -1000.0 <= r["mean"] <= 50.0 and -1000.0 <= r["exact"] <= 50.0
        assert r["stderr"] >= 0 and math.isfinite(r["stderr"]) and r["plan_seconds"] > 0
        assert abs(r["mean"] - r["exact"]) < 6 * r["stderr"] + 1e-9 + (
            6 * r["stderr_draws"] if math.isfinite(r["stderr_draws"]) else 0.0
        )
    with (run_dir / "results.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == n_records
    assert {"method", "mean", "stderr", "exact", "plan_seconds"} <= set(rows[0])
    assert (run_dir / "noise_curve.png").stat().st_size > 1000
    return recs


def test_train_then_evaluate_in_process(entry, tmp_path):
    train, evaluate = entry
    cfg = compose_config("train", [*TINY_TRAIN, *TINY_EVAL, "evaluate_after=true"])
    metrics = train.train(OmegaConf.to_object(cfg), tmp_path / "train")
    run = tmp_path / "train"
    saved = json.loads((run / "metrics.json").read_text())
    for key in (
        "method",
        "reward_weights",
        "edge_weights",
        "objective",
        "iterations",
        "train_seconds",
        "grad_norm",
        "separable",
    ):
        assert key in saved
    assert saved["method"] == "sal" and saved["iterations"] <= 2
    assert saved["reward_weights"][0] == 1.0 and saved["reward_weights"][1] < 0
    assert len(saved["edge_weights"]) == 1 and math.isfinite(saved["objective"])
    assert metrics["objective"] == saved["objective"]
    assert list((run / "tensorboard").glob("events.out.tfevents.*"))
    assert (run / "policy_test1_50.png").is_file()
    _check_results(run, "sal", 2)

    model = load_checkpoint(run / "checkpoint.pt")
    np.testing.assert_allclose(model.theta.numpy(), saved["reward_weights"])
    np.testing.assert_allclose(model.lam.numpy(), saved["edge_weights"])

    ecfg = compose_config(
        "evaluate",
        [f"checkpoint={run / 'checkpoint.pt'}", "logger=none", "progress=false", *TINY_EVAL],
    )
    summary = evaluate.evaluate(OmegaConf.to_object(ecfg), tmp_path / "eval")
    recs = json.loads((tmp_path / "eval" / "results.json").read_text())["records"]
    assert summary["eval_mean"] == {
        f"sal/test1@{p:g}": r["mean"] for p, r in zip((0, 0.5), recs, strict=False)
    }

    # the same seed gives the same noise maps and trials: identical numbers (but for timings)
    def strip(rs):
        return [{k: v for k, v in r.items() if k != "plan_seconds"} for r in rs]

    assert strip(recs) == strip(_check_results(tmp_path / "eval", "sal", 2))
    assert strip(recs) == strip(_check_results(run, "sal", 2))


def test_evaluate_rejects_no_model(entry, tmp_path):
    _, evaluate = entry
    with pytest.raises(ValueError, match="checkpoint=PATH"):
        evaluate.evaluate(OmegaConf.to_object(compose_config("evaluate", [])), tmp_path / "e")
    assert not (tmp_path / "e").exists()  # refused at start-up: no run folder


def test_common_random_numbers_across_methods():
    kw = {
        "maps": ["test1"],
        "noise_levels": [0.3],
        "noise_draws": 2,
        "num_trials": 200,
        "figure_noise_levels": [0.3],
        "progress": False,
        "seed": 7,
    }
    a = evaluate_gridworld(([1.2, -18.0], [0.28]), method="sal", **kw)
    b = evaluate_gridworld(([1.2, -20.7], []), method="maxent", planner="greedy", **kw)
    np.testing.assert_array_equal(a.snapshots[0].phi2, b.snapshots[0].phi2)
    assert a.records[0]["method"] == "sal" and b.records[0]["method"] == "maxent"
    c = evaluate_gridworld(([1.2, -18.0], [0.28]), method="sal", **{**kw, "seed": 8})
    assert not np.array_equal(a.snapshots[0].phi2, c.snapshots[0].phi2)


def test_checkpoint_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.pt"):
        load_checkpoint(tmp_path / "nope.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="could not be read"):
        load_checkpoint(bad)
    torch.save({"hello": 1}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not a salnet.checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    (tmp_path / "text.pt").write_text("hello, I am a text file\n" * 20)  # issue 10 point 5
    with pytest.raises(ValueError, match="text.pt.*could not be read"):
        load_checkpoint(tmp_path / "text.pt")
    model = model_from_weights([1.0, -3.0], [], method="maxent")
    save_checkpoint(tmp_path / "ok.pt", model, config={"a": 1})
    back = load_checkpoint(tmp_path / "ok.pt")
    assert back.edge is None and back.method == "maxent"
    np.testing.assert_array_equal(back.theta.numpy(), [1.0, -3.0])


def test_evaluate_script_with_paper_weights(tmp_path):
    out = tmp_path / "ev"
    res = _run(
        "evaluate.py",
        "weights.reward=[1.2,-18.0]",
        "weights.edge=[0.28]",
        "weights.method=sal_paper",
        "progress=false",
        *TINY_EVAL,
        f"hydra.run.dir={out}",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    _check_results(out, "sal_paper", 2)
    assert (out / "policy_test1_50.png").is_file()
    assert list((out / "tensorboard").glob("events.out.tfevents.*"))


def test_evaluate_script_needs_a_model(tmp_path):
    res = _run("evaluate.py", f"hydra.run.dir={tmp_path}")
    assert res.returncode != 0 and "checkpoint=PATH" in res.stderr
    assert "Traceback" in res.stderr  # HYDRA_FULL_ERROR=1 (set by _run) keeps the stack trace


def test_bad_setting_ends_the_script_with_its_message_only(tmp_path):
    """A typo is one line on stderr (exit status 1), not a traceback (``_run`` above sets
    HYDRA_FULL_ERROR=1, which keeps the stack trace: ``test_evaluate_script_needs_a_model``)."""
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    res = subprocess.run(
        [sys.executable, "train.py", "env.eval.maps=[test1,tset2]", f"hydra.run.dir={tmp_path}"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert res.returncode == 1
    assert res.stderr.startswith(
        "train.py: error: env.eval.maps: 'tset2' is neither a shipped map"
    ), res.stderr[-2000:]
    assert "Traceback" not in res.stderr


def _untimed(obj):
    """``obj`` without its timings (keys ending in ``seconds``)."""
    if isinstance(obj, dict):
        return {k: _untimed(v) for k, v in obj.items() if not k.endswith("seconds")}
    return [_untimed(v) for v in obj] if isinstance(obj, list) else obj


def test_joblib_multirun_and_compare(entry, tmp_path):
    sweep = tmp_path / "sweep"
    res = _run(
        "train.py",
        "-m",
        "hydra/launcher=joblib",
        "hydra.launcher.n_jobs=2",
        "method=sal,maxent",
        "evaluate_after=true",
        "logger=none",
        *TINY_TRAIN,
        *TINY_EVAL,
        f"hydra.sweep.dir={sweep}",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    runs = sorted(p.name for p in sweep.iterdir() if p.is_dir())
    assert runs == ["0_sal", "1_maxent"]
    assert json.loads((sweep / "1_maxent" / "metrics.json").read_text())["edge_weights"] == []
    # the joblib workers give exactly the numbers of a plain in-process (basic-launcher) run
    train, _ = entry
    for job, method in (("0_sal", "sal"), ("1_maxent", "maxent")):
        cfg = compose_config(
            "train",
            [f"method={method}", "evaluate_after=true", "logger=none", *TINY_TRAIN, *TINY_EVAL],
        )
        train.train(OmegaConf.to_object(cfg), tmp_path / method)
        for name in ("metrics.json", "results.json"):
            here = _untimed(json.loads((tmp_path / method / name).read_text()))
            assert here == _untimed(json.loads((sweep / job / name).read_text())), (job, name)
    paths = compare([sweep])
    table = paths["md"].read_text()
    assert "test1 / sal" in table and "test1 / maxent" in table
    with paths["csv"].open() as fh:
        assert len(list(csv.DictReader(fh))) == 4
    assert paths["png"].stat().st_size > 1000
    import shutil

    shutil.rmtree(sweep / "1_maxent")  # a job that never started: no folder at all
    with pytest.raises(ValueError, match=r"missing: jobs \[1\] of the 2 in"):
        compare([sweep])


@pytest.mark.slow
def test_submitit_local_multirun(tmp_path):
    sweep = tmp_path / "sweep"
    res = _run(
        "train.py",
        "-m",
        "hydra/launcher=submitit_local",
        "hydra.launcher.timeout_min=5",
        "method=maxent",
        "logger=none",
        *TINY_TRAIN,
        f"hydra.sweep.dir={sweep}",
        timeout=300,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    assert (sweep / "0_maxent" / "metrics.json").is_file()
