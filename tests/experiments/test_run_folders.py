"""Fault injection for the run-folder contract (issue 19): nothing a run does can delete or mix
what it did not write. Foreign files, checkouts and inputs survive ``overwrite``; one writer per
folder (a second process, a stale lock); refused runs and sweeps rewrite no metadata; resume
re-runs a job whose input files changed and equals an uninterrupted run after SIGKILL; names
from checkpoints never leave the run folder; compare refuses mixed planners; signals end a
whole sweep."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hydra_helpers import ROOT, SCRIPT_ENV, SMOKE_TRAIN, run_script, typed_config
from omegaconf import OmegaConf

from salnet.experiments.checkpoint import save_checkpoint
from salnet.experiments.gridworld import model_from_weights
from salnet.experiments.runs import (
    LOCK,
    Manifest,
    RunFolderBusy,
    RunLock,
    active_run,
    check_run_dir_allowed,
    prepare_run_dir,
    read_manifest,
    safe_name,
    write_text,
)

TINY = SMOKE_TRAIN
TINY_EVAL = [
    "env.eval.noise_levels=[0.5]",
    "env.eval.noise_draws=1",
    "env.eval.num_trials=50",
    "env.eval.maps=[test1]",
    "env.eval.figure_noise_levels=[0.5]",
    "progress=false",
    "logger=none",
]
ENV = SCRIPT_ENV
_cfg = typed_config


def _tree(folder: Path) -> dict[str, bytes]:
    return {
        p.relative_to(folder).as_posix(): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _script(*args: str, cwd: Path = ROOT, timeout: float = 300) -> subprocess.CompletedProcess:
    return run_script(*args, cwd=cwd, timeout=timeout)


def _fake_run(folder: Path, outputs: dict[str, str]) -> None:
    """A finished salnet run in ``folder`` writing ``outputs`` (path -> text) the salnet way."""
    m = Manifest(kind="train", config_hash="0" * 16)
    with active_run(folder, m):
        m.write(folder)
        for rel, text in outputs.items():
            write_text(folder / rel, text)
        m.finish(folder)


# ---------------------------------------------------------------- item 1: overwrite ownership
def test_overwrite_never_touches_foreign_files(tmp_path):
    """The old code removed everything in the folder (``shutil.rmtree`` of each entry)."""
    run = tmp_path / "run"
    _fake_run(run, {"metrics.json": "{}", "figs/a.png": "png"})
    (run / "my_thesis").mkdir()
    (run / "my_thesis" / "chapter1.tex").write_text("months of work")
    (run / "data.csv").write_text("1,2\n")
    (run / "old_sweep" / "0_sal").mkdir(parents=True)
    before = _tree(run)
    for overwrite in (False, True):
        with pytest.raises(ValueError, match=r"not outputs of a salnet run \(data.csv, my_thesis"):
            prepare_run_dir(run, overwrite=overwrite)
        assert _tree(run) == before
    assert "old_sweep/0_sal/" in str(pytest.raises(ValueError, prepare_run_dir, run).value)


def test_overwrite_removes_exactly_the_listed_outputs(tmp_path):
    run = tmp_path / "run"
    _fake_run(run, {"metrics.json": "{}", "figs/a.png": "png"})
    (run / "train.log").write_text("log of the run being started")
    (run / ".metrics.json.abc.tmp.json").write_text("half")  # an interrupted atomic write
    assert read_manifest(run)["outputs"] == ["figs/a.png", "metrics.json"]
    with pytest.raises(FileExistsError, match="already holds outputs"):
        prepare_run_dir(run)
    prepare_run_dir(run, overwrite=True)
    assert _tree(run) == {"train.log": b"log of the run being started"}


def test_a_forged_manifest_cannot_reach_outside_its_folder(tmp_path):
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "precious.txt").write_text("keep me")
    run = tmp_path / "run"
    _fake_run(run, {"metrics.json": "{}"})
    m = read_manifest(run)
    m["outputs"] += ["../victim/precious.txt", str(victim / "precious.txt")]
    m["output_dirs"] = ["../victim", str(victim), ".", ""]
    (run / "manifest.json").write_text(json.dumps(m))
    prepare_run_dir(run, overwrite=True)
    assert (victim / "precious.txt").read_text() == "keep me"
    assert not (run / "metrics.json").exists()


def test_overwrite_never_removes_an_input_being_read(entry, tmp_path):
    """``evaluate.py checkpoint=runs/x/checkpoint.pt hydra.run.dir=runs/x overwrite=true`` deleted
    the checkpoint it was evaluating."""
    train, evaluate = entry
    run = tmp_path / "x"
    train.train(_cfg("train", TINY), run)
    before = _tree(run)
    cfg = _cfg("evaluate", [f"checkpoint={run / 'checkpoint.pt'}", "overwrite=true", *TINY_EVAL])
    with pytest.raises(ValueError, match=r"would remove .*checkpoint.pt.*an input of this run"):
        evaluate.evaluate(cfg, run)
    assert _tree(run) == before


@pytest.mark.parametrize("marker", [".git", "pyproject.toml", "home", "root"])
def test_checkouts_and_home_directories_are_never_run_folders(entry, tmp_path, monkeypatch, marker):
    """``train.py hydra.run.dir=. overwrite=true`` inside a clone removed the checkout."""
    train, _ = entry
    folder = tmp_path / "clone"
    folder.mkdir()
    (folder / "README.md").write_text("mine")
    if marker == "home":
        monkeypatch.setenv("HOME", str(folder))
    elif marker == "root":
        folder = Path("/")
    elif marker == ".git":
        (folder / ".git").mkdir()
        (folder / ".git" / "HEAD").write_text("ref: refs/heads/main\n")
    else:
        (folder / marker).write_text("[project]\n")
    with pytest.raises(ValueError, match="refused: it (holds|is)"):
        check_run_dir_allowed(folder)
    if marker != "root":
        before = _tree(folder)
        with pytest.raises(ValueError, match="refused"):
            train.train(_cfg("train", [*TINY, "overwrite=true"]), folder)
        assert _tree(folder) == before


# ---------------------------------------------------------------- item 2: one writer per folder
_HOLD = """
import sys, time
from salnet.experiments.runs import RunLock
RunLock(sys.argv[1]).acquire()
print("locked", flush=True)
time.sleep(120)
"""


def test_a_second_process_is_refused_and_a_stale_lock_needs_resume(entry, tmp_path):
    """``resume=true`` beside a live run removed its outputs and both wrote into one folder."""
    train, _ = entry
    run = tmp_path / "run"
    holder = subprocess.Popen(
        [sys.executable, "-c", _HOLD, str(run)],
        cwd=ROOT,
        env={**ENV, "PYTHONPATH": str(ROOT)},
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        for flags in ([], ["resume=true"], ["overwrite=true"]):
            with pytest.raises(RunFolderBusy, match=rf"in use by pid {holder.pid} on host"):
                train.train(_cfg("train", [*TINY, *flags]), run)
        assert sorted(os.listdir(run)) == [LOCK]
    finally:
        holder.kill()
        holder.wait()
    # the holder died without releasing: reported, taken over only with resume=true
    with pytest.raises(RunFolderBusy, match=rf"left locked by pid {holder.pid}.*resume=true"):
        train.train(_cfg("train", TINY), run)
    train.train(_cfg("train", [*TINY, "resume=true"]), run)
    assert read_manifest(run)["status"] == "finished" and not (run / LOCK).exists()


def test_lock_in_one_process_is_exclusive_and_released(tmp_path):
    with RunLock(tmp_path) as lock:
        info = json.loads(lock.path.read_text())
        assert info["pid"] == os.getpid() and info["host"] and info["started"]
        with pytest.raises(RunFolderBusy, match="in use by"):
            RunLock(tmp_path).acquire()
    assert not (tmp_path / LOCK).exists()
    RunLock(tmp_path).acquire().release()


def test_a_full_disk_mid_run_leaves_an_incomplete_folder_that_resume_finishes(
    entry, tmp_path, monkeypatch
):
    """ENOSPC while the checkpoint is written: no half file, no temporary left, the manifest
    says failed (not finished), and ``resume=true`` re-runs it to the uninterrupted result."""
    import errno

    from salnet.experiments import checkpoint

    train, _ = entry
    ref, run = tmp_path / "ref", tmp_path / "run"
    expected = train.train(_cfg("train", TINY), ref)
    real_save = checkpoint.torch.save

    def full_disk(obj, f, *a, **k):
        Path(f).write_bytes(b"half")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(checkpoint.torch, "save", full_disk)
    with pytest.raises(OSError, match="No space left"):
        train.train(_cfg("train", TINY), run)
    m = read_manifest(run)
    assert m["status"] == "failed" and "No space left" in m["error"]
    assert sorted(os.listdir(run)) == ["manifest.json"]  # no checkpoint, no temporary, no lock
    monkeypatch.setattr(checkpoint.torch, "save", real_save)
    assert (
        train.train(_cfg("train", [*TINY, "resume=true"]), run)["reward_weights"]
        == (expected["reward_weights"])
    )
    assert read_manifest(run)["status"] == "finished"


def test_an_unwritable_folder_is_a_clear_error(tmp_path, monkeypatch):
    import errno

    real_open = os.open

    def read_only(path, flags, *a):
        if str(path).endswith(LOCK):
            raise OSError(errno.EROFS, "Read-only file system", str(path))
        return real_open(path, flags, *a)

    monkeypatch.setattr(os, "open", read_only)
    with pytest.raises(ValueError, match=r"cannot be written \(Read-only file system\)"):
        RunLock(tmp_path / "run").acquire()


# -------------------------------------------------------------- item 3: nothing before the decision
def test_a_refused_run_rewrites_no_metadata(entry, tmp_path):
    """Hydra rewrote ``.hydra/overrides.yaml`` (``method=maxent`` beside a SAL checkpoint)."""
    train, _ = entry
    run = tmp_path / "run"
    meta = {".hydra/overrides.yaml": "- method=sal\n"}
    train.train(_cfg("train", TINY), run, metadata=meta)
    assert (run / ".hydra" / "overrides.yaml").read_text() == "- method=sal\n"
    before = _tree(run)
    with pytest.raises(FileExistsError):
        train.train(
            _cfg("train", [*TINY, "method=maxent"]),
            run,
            metadata={".hydra/overrides.yaml": "- method=maxent\n"},
        )
    assert _tree(run) == before


def test_scripts_write_no_metadata_before_refusing(tmp_path):
    run = tmp_path / "run"
    res = _script("train.py", *TINY, f"hydra.run.dir={run}")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "- trainer.max_iter=3" in (run / ".hydra" / "overrides.yaml").read_text()
    assert {"config.yaml", "hydra.yaml"} <= set(os.listdir(run / ".hydra"))
    assert oct((run / "checkpoint.pt").stat().st_mode & 0o777) == oct(0o666 & ~_umask())
    before = _tree(run)
    res = _script("train.py", *TINY, "method=maxent", f"hydra.run.dir={run}")
    assert res.returncode != 0 and "already holds outputs" in res.stderr
    assert _tree(run) == before
    # a second sweep into a sweep folder is refused before Hydra writes multirun.yaml
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / "multirun.yaml").write_text("hydra: {overrides: {task: [method=sal]}}\n")
    res = _script("train.py", "-m", "method=maxent", *TINY, f"hydra.sweep.dir={sweep}")
    assert res.returncode != 0 and "already holds a sweep" in res.stderr, res.stderr[-2000:]
    assert sorted(os.listdir(sweep)) == ["multirun.yaml"]
    assert "method=sal" in (sweep / "multirun.yaml").read_text()


@pytest.mark.slow
def test_resume_of_another_sweep_and_a_locked_sweep_folder_are_refused(tmp_path):
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / "multirun.yaml").write_text("hydra: {overrides: {task: [method=sal]}}\n")
    res = _script(
        "train.py", "-m", "method=maxent", *TINY, "resume=true", f"hydra.sweep.dir={sweep}"
    )
    assert res.returncode != 0 and "holds another sweep" in res.stderr, res.stderr[-2000:]
    assert sorted(os.listdir(sweep)) == ["multirun.yaml"]
    with RunLock(sweep):
        res = _script("train.py", "-m", "method=sal", *TINY, f"hydra.sweep.dir={sweep}")
    assert res.returncode != 0 and "in use by pid" in res.stderr, res.stderr[-2000:]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# ---------------------------------------------------------------- item 4: resume knows its inputs
def test_resume_reruns_a_job_whose_map_file_changed(entry, tmp_path):
    """After editing the map file, ``resume=true`` kept the stale result."""
    train, _ = entry
    shipped = ROOT / "salnet" / "envs" / "maps" / "train.txt"
    map_file = tmp_path / "my_map.txt"
    shutil.copy(shipped, map_file)
    run = tmp_path / "run"
    flags = [*TINY, f"env.train_map={map_file}", "resume=true"]
    first = train.train(_cfg("train", flags), run)
    m = read_manifest(run)
    assert m["inputs"]["env.train_map"]["path"] == str(map_file)
    stamp = (run / "checkpoint.pt").stat().st_mtime_ns
    assert train.train(_cfg("train", flags), run) == first  # unchanged: skipped
    assert (run / "checkpoint.pt").stat().st_mtime_ns == stamp
    lines = map_file.read_text().splitlines()
    rows = [i for i, line in enumerate(lines) if line and not line.startswith(";")]
    for i in rows[:2]:
        lines[i] = "#" * len(lines[i])  # two more rows of bad cells
    map_file.write_text("\n".join(lines) + "\n")
    again = train.train(_cfg("train", flags), run)
    m2 = read_manifest(run)
    assert m2["config_hash"] == m["config_hash"] and m2["identity"] != m["identity"]
    assert m2["inputs"]["env.train_map"]["sha256"] != m["inputs"]["env.train_map"]["sha256"]
    assert (run / "checkpoint.pt").stat().st_mtime_ns != stamp
    assert again["reward_weights"] != first["reward_weights"]


# ---------------------------------------------------------------- item 5: names are data
@pytest.mark.parametrize(
    "name",
    ["../../../x", "/tmp/abs_salnet_test", "nul\0byte", "a" * 300, "..", "", ".hidden"],
    ids=["traversal", "absolute", "nul", "long", "dotdot", "empty", "hidden"],
)
def test_safe_name_is_one_harmless_component(name):
    out = safe_name(name)
    assert out and "/" not in out and "\0" not in out and not out.startswith(".")
    assert len(out) <= 64 + 9 and out not in (".", "..")
    assert safe_name("sal_paper") == "sal_paper"
    assert safe_name("a/b") != safe_name("a_b")  # changed names stay distinct


def test_writes_outside_the_active_run_are_refused(tmp_path):
    run = tmp_path / "run"
    m = Manifest(kind="evaluate", config_hash="0" * 16)
    with active_run(run, m):
        m.write(run)
        for bad in (run / ".." / "escape.json", tmp_path / "elsewhere.json"):
            with pytest.raises(ValueError, match="outside the run folder"):
                write_text(bad, "x")
        (run / "link").symlink_to(tmp_path)
        with pytest.raises(ValueError, match="outside the run folder"):
            write_text(run / "link" / "through.json", "x")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


@pytest.mark.filterwarnings("ignore:Glyph", "ignore:constrained_layout")
def test_traversal_labels_from_checkpoints_stay_in_the_run_folder(entry, tmp_path):
    """A checkpoint labelled ``../../../x`` made evaluate.py write PNGs three levels up."""
    _, evaluate = entry
    deep = tmp_path / "a" / "b" / "c"
    labels = ["../../../x", str(tmp_path / "abs"), "nul\0byte", "L" * 300]
    paths = []
    for k, label in enumerate(labels):
        model = model_from_weights([1.2, -18.0], [0.28], method=label)
        paths.append(save_checkpoint(tmp_path / f"ck{k}.pt", model, env="gridworld"))
    run = deep / "run"
    evaluate.evaluate(
        _cfg("evaluate", [f"checkpoints=[{','.join(map(str, paths))}]", *TINY_EVAL]), run
    )
    outside = [
        p for p in tmp_path.rglob("*") if p.is_file() and run not in p.parents and p.suffix != ".pt"
    ]
    assert outside == []
    pngs = [p.name for p in run.glob("policy_*.png")]
    assert len(pngs) == len(labels) and all(len(n) < 120 for n in pngs)
    assert set(json.loads((run / "results.json").read_text())["method"]) == set(labels)


# ------------------------------------------------------------- item 6: the planner is in the number
def _job(root: Path, name: str, planner: str) -> None:
    job = root / name
    recs = [
        {"method": name, "map": "test1", "noise": 0.0, "mean": 1.0, "stderr": 0.1, "exact": 1.0}
    ]
    protocol = {"seed": 0, "planner": planner, "planner_options": {}, "planner_discount": 1.0}
    _fake_run(job, {"results.json": json.dumps({"records": recs, "protocol": protocol})})


def test_compare_refuses_mixed_planners_unless_told(tmp_path):
    from salnet.experiments.compare import collect_results

    _job(tmp_path, "sal", "greedy")
    _job(tmp_path, "maxent", "alpha_expansion")
    with pytest.raises(ValueError, match=r"mixed planners: .*--compare-planners"):
        collect_results([tmp_path])
    rows = collect_results([tmp_path], compare_planners=True)
    assert {(r["method"], r["planner"]) for r in rows} == {
        ("maxent", "alpha_expansion"),
        ("sal", "greedy"),
    }


def test_results_record_the_planner(entry, tmp_path):
    _, evaluate = entry
    cfg = _cfg(
        "evaluate", ["weights=sal_paper", "planner=icm", "planner.options.max_iters=7", *TINY_EVAL]
    )
    evaluate.evaluate(cfg, tmp_path)
    protocol = json.loads((tmp_path / "results.json").read_text())["protocol"]
    assert protocol["planner"] == "icm" and protocol["planner_options"] == {"max_iters": 7}


# ---------------------------------------------------------------- item 9: SIGKILL, then resume
@pytest.mark.slow
def test_two_scripts_started_at_once_into_one_folder(tmp_path):
    """One of them writes the folder, the other is refused; the result is one run's, whole."""
    run = tmp_path / "run"
    procs = {
        method: subprocess.Popen(
            [sys.executable, "train.py", *TINY, f"method={method}", f"hydra.run.dir={run}"],
            cwd=ROOT,
            env=ENV,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for method in ("sal", "maxent")
    }
    errs = {m: p.communicate(timeout=300)[1] for m, p in procs.items()}
    ok = [m for m, p in procs.items() if p.returncode == 0]
    assert len(ok) == 1, errs
    (loser,) = set(procs) - set(ok)
    assert "in use by pid" in errs[loser] or "already holds outputs" in errs[loser]
    m = read_manifest(run)
    assert m["status"] == "finished"
    assert json.loads((run / "metrics.json").read_text())["method"] == ok[0]
    assert f"method={ok[0]}" in (run / ".hydra" / "overrides.yaml").read_text()


def _kill_when_running(proc: subprocess.Popen, run: Path, delay: float) -> None:
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            m = read_manifest(run)
        except ValueError:
            m = None
        if m is not None and m["status"] == "running":
            time.sleep(delay)
            break
        time.sleep(0.02)
    proc.kill()
    proc.wait(timeout=60)


@pytest.mark.slow
def test_sigkill_then_resume_equals_an_uninterrupted_run(tmp_path):
    flags = [
        "weights=sal_paper",
        "env.eval.noise_levels=[0.2,0.6]",
        "env.eval.noise_draws=2",
        "env.eval.num_trials=2000",
        "env.eval.maps=[test1]",
        "env.eval.figure_noise_levels=[0.2]",
        "progress=false",
    ]
    ref, run = tmp_path / "ref", tmp_path / "run"
    res = _script("evaluate.py", *flags, f"hydra.run.dir={ref}")
    assert res.returncode == 0, res.stderr[-3000:]
    proc = subprocess.Popen(
        [sys.executable, "evaluate.py", *flags, f"hydra.run.dir={run}"],
        cwd=ROOT,
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    _kill_when_running(proc, run, 0.5)
    m = read_manifest(run)
    assert m["status"] == "running" and (run / LOCK).exists()  # killed: nothing could clean up
    res = _script("evaluate.py", *flags, f"hydra.run.dir={run}")
    assert res.returncode != 0 and "resume=true" in res.stderr
    res = _script("evaluate.py", *flags, "resume=true", f"hydra.run.dir={run}")
    assert res.returncode == 0, res.stderr[-3000:]
    assert read_manifest(run)["status"] == "finished"

    def records(folder):
        recs = json.loads((folder / "results.json").read_text())["records"]
        return [{k: v for k, v in r.items() if k != "plan_seconds"} for r in recs]

    assert records(run) == records(ref)
    assert sorted(p.name for p in run.iterdir()) == sorted(p.name for p in ref.iterdir())


# ---------------------------------------------------------------- item 7: signals end the sweep
@pytest.mark.slow
@pytest.mark.parametrize("launcher", ["joblib", "basic"])
def test_sigterm_ends_the_whole_sweep(tmp_path, launcher):
    """After SIGTERM to a joblib sweep, loky workers kept running and finished jobs."""
    sweep = tmp_path / "sweep"
    args = [
        "train.py",
        "-m",
        "method=sal,maxent",
        "trainer.progress=false",
        "logger=none",
        "env.learning_horizon=50",
        "env.learning_discount=1.0",
        f"hydra.sweep.dir={sweep}",
    ]
    if launcher == "joblib":
        args += ["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"]
    proc = subprocess.Popen(
        [sys.executable, *args],
        cwd=ROOT,
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    want = 2 if launcher == "joblib" else 1
    deadline = time.monotonic() + 180
    workers: set[int] = set()
    while time.monotonic() < deadline and proc.poll() is None:
        for lock in sweep.glob(f"*/{LOCK}"):
            try:
                workers.add(json.loads(lock.read_text())["pid"])
            except (OSError, ValueError, KeyError):
                pass
        if len(workers) >= want:
            break
        time.sleep(0.05)
    assert len(workers) >= want, "the jobs did not start"
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    proc.communicate(timeout=60)
    assert proc.returncode != 0
    # the parent SIGTERMs its workers and SIGKILLs them after 5 s: none may outlive that (on a
    # loaded machine they can take a moment to exit)
    end = time.monotonic() + 15
    alive = [pid for pid in workers if pid != proc.pid]
    while alive and time.monotonic() < end:
        time.sleep(0.2)
        alive = [pid for pid in alive if Path(f"/proc/{pid}").exists()]
    assert alive == [], f"workers still running: {alive}"
    statuses = {
        job.name: (read_manifest(job) or {}).get("status")
        for job in sweep.iterdir()
        if job.is_dir()
    }
    assert statuses and set(statuses.values()) <= {"failed"}, statuses
    assert not (sweep / LOCK).exists()


def test_a_resumed_sweep_is_the_same_sweep_whatever_the_launcher_and_flags():
    from salnet.experiments.hydra_glue import sweep_overrides

    def cfg(task, params=None):
        return OmegaConf.create(
            {"hydra": {"overrides": {"task": task}, "sweeper": {"params": params or {}}}}
        )

    first = cfg(["method=sal,maxent", "trainer.max_iter=3"])
    again = cfg(["trainer.max_iter=3", "method=sal,maxent", "resume=true", "hydra/launcher=joblib"])
    assert sweep_overrides(first) == sweep_overrides(again)
    assert sweep_overrides(first) != sweep_overrides(cfg(["method=sal", "trainer.max_iter=3"]))
    assert sweep_overrides(cfg([], {"+fig2_row": "sal,maxent"})) == ["+fig2_row=sal,maxent"]
