"""The few pieces that must see Hydra (used only by ``train.py`` / ``evaluate.py`` and their
configs): the run's Hydra metadata, written by salnet once a run is accepted, and the sweep
folder guard, a Hydra callback that runs before Hydra writes anything of a sweep.

Why: Hydra writes ``.hydra/*.yaml`` into a run folder and ``multirun.yaml`` into a sweep folder
*before* the task function runs, so a run that salnet then refuses (a used folder, one locked by
another process) would already have rewritten the metadata of the run that is there. The configs
therefore set ``hydra.output_subdir: null`` (Hydra writes no ``.hydra``; the entry scripts pass
:func:`hydra_metadata` to the runner, which writes it after its checks) and register
:class:`SweepGuard` (``hydra.callbacks``), which before the sweeper starts:

* refuses a sweep folder that can never be one
  (:func:`~salnet.experiments.runs.check_run_dir_allowed`);
* takes the sweep folder's :class:`~salnet.experiments.runs.RunLock` for the whole sweep (a
  second sweep into the same folder is refused while the first runs);
* refuses a folder that already holds a sweep (``multirun.yaml``) unless ``resume=true`` or
  ``overwrite=true`` *and* the same sweep overrides (another sweep's jobs would mix), and one
  holding anything else;
* turns SIGTERM / SIGINT into the end of the whole sweep: worker processes (joblib / loky,
  submitit) are sent SIGTERM, then SIGKILL after a grace period, jobs still ``running`` are marked
  ``failed``, and the process exits with status ``128 + signal``.
"""

from __future__ import annotations

import atexit
import contextlib
import fcntl
import logging
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from salnet.experiments.runs import (
    LOCK,
    MANIFEST,
    RunLock,
    check_run_dir_allowed,
    read_manifest,
    write_json,
)

logger = logging.getLogger(__name__)

__all__ = ["SweepGuard", "descendants", "hydra_metadata", "sweep_overrides"]

#: seconds workers get to end after SIGTERM before SIGKILL.
GRACE_SECONDS = 5.0
#: overrides that do not change what a sweep computes (flags, Hydra settings, the launcher).
_FLAGS = ("resume", "overwrite", "progress", "tags", "hydra.", "hydra/")


def hydra_metadata(cfg: DictConfig) -> dict[str, str]:
    """What Hydra's ``output_subdir`` would hold (``.hydra/config.yaml``, ``hydra.yaml``,
    ``overrides.yaml``), as texts for the runner to write once the run is accepted."""
    # a DictConfig with the `hydra` node inside a run (hydra types it HydraConf | None)
    hydra_cfg: Any = HydraConfig.instance().cfg
    return {
        ".hydra/config.yaml": OmegaConf.to_yaml(cfg),
        ".hydra/hydra.yaml": OmegaConf.to_yaml(hydra_cfg),
        ".hydra/overrides.yaml": OmegaConf.to_yaml(hydra_cfg.hydra.overrides.task),
    }


def descendants(pid: int) -> list[int]:
    """Every live descendant process of ``pid`` (Linux ``/proc``; empty elsewhere)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").glob("[0-9]*"):
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        if fields and fields[0] != "Z":
            children.setdefault(int(fields[1]), []).append(int(entry.name))
    out, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def _alive(pids: list[int]) -> list[int]:
    left = []
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            continue
        if state[state.rindex(")") + 2 :].split()[0] != "Z":
            left.append(pid)
    return left


def _key(override: str) -> str:
    return override.lstrip("+~").split("=", 1)[0]


def sweep_overrides(cfg: Any) -> list[str]:
    """The overrides that define a multirun's jobs (sweeper params and task overrides, sorted),
    without the flags of ``_FLAGS`` (``resume``, ``overwrite``, Hydra settings, the
    launcher): two launches with the same list are the same sweep."""
    task = OmegaConf.select(cfg, "hydra.overrides.task") or []
    params = OmegaConf.select(cfg, "hydra.sweeper.params") or {}
    found = [f"{k}={v}" for k, v in params.items()] + [str(o) for o in task]
    return sorted(o for o in found if not _key(o).startswith(_FLAGS))


class SweepGuard(Callback):
    """Hydra callback guarding a multirun's sweep folder (see the module docstring)."""

    def __init__(self) -> None:
        self._lock: RunLock | None = None
        self._sweep: Path | None = None

    @staticmethod
    def _refuse(config: DictConfig, exc: Exception) -> None:
        # Hydra turns a callback's exceptions into warnings: SystemExit is what stops the sweep
        app = OmegaConf.select(config, "hydra.job.name") or "salnet"
        raise SystemExit(f"{app}.py: error: {exc}")

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        sweep = Path(str(OmegaConf.select(config, "hydra.sweep.dir")))
        resume = bool(OmegaConf.select(config, "resume", default=False))
        overwrite = bool(OmegaConf.select(config, "overwrite", default=False))
        try:
            check_run_dir_allowed(sweep, what="sweep folder")
            self._lock = RunLock(sweep, take_stale=resume, what="sweep folder").acquire()
            atexit.register(self._release)
            old = sweep / "multirun.yaml"
            if old.is_file():
                if not (resume or overwrite):
                    raise FileExistsError(
                        f"sweep folder {str(sweep)!r} already holds a sweep ({old.name}); pass "
                        "resume=true to re-run its unfinished jobs, or choose another "
                        "hydra.sweep.dir"
                    )
                before, now = sweep_overrides(OmegaConf.load(old)), sweep_overrides(config)
                if before != now:
                    raise FileExistsError(
                        f"sweep folder {str(sweep)!r} holds another sweep (overrides {before}, "
                        f"not {now}); its jobs would mix with this one's: choose another "
                        "hydra.sweep.dir"
                    )
            else:
                other = sorted(p.name for p in sweep.iterdir() if p.name != LOCK)
                if other:
                    raise FileExistsError(
                        f"sweep folder {str(sweep)!r} holds files of no salnet sweep "
                        f"({', '.join(other[:5])}); choose another hydra.sweep.dir"
                    )
        except (ValueError, FileExistsError) as exc:
            self._release()
            self._refuse(config, exc)
        self._sweep = sweep
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self._on_signal)

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        self._release()

    def _release(self) -> None:
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def _on_signal(self, signum: int, frame: Any) -> None:
        kids = descendants(os.getpid())
        if not kids:  # basic launcher: the job runs here and marks itself failed
            self._release()
            if signum == signal.SIGINT:
                raise KeyboardInterrupt
            from salnet.experiments.runs import Terminated

            raise Terminated(f"terminated by signal {signum}")
        logger.warning("signal %d: ending the sweep's %d worker processes", signum, len(kids))
        for pid in kids:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGTERM)
        deadline = time.monotonic() + GRACE_SECONDS
        while _alive(kids) and time.monotonic() < deadline:
            time.sleep(0.1)
        for pid in _alive(kids) + _alive(descendants(os.getpid())):
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
        deadline = time.monotonic() + GRACE_SECONDS
        while _alive(kids) and time.monotonic() < deadline:
            time.sleep(0.05)
        if self._sweep is not None:
            mark_interrupted(self._sweep, f"Terminated: the sweep ended by signal {signum}")
        self._release()
        sys.stderr.write(f"sweep ended by signal {signum}\n")
        sys.stderr.flush()
        os._exit(128 + signum)


def mark_interrupted(sweep: str | Path, error: str) -> list[Path]:
    """Marks ``failed`` every job of ``sweep`` whose manifest still says ``running`` although
    no process holds its lock (its worker was killed); returns those job folders."""
    marked = []
    for path in sorted(Path(sweep).glob(f"*/{MANIFEST}")):
        job = path.parent
        try:
            m = read_manifest(job)
        except ValueError:
            continue
        if not m or m.get("status") != "running" or _lock_held(job / LOCK):
            continue
        m.update(status="failed", error=error)
        write_json(path, m)
        marked.append(job)
    return marked


def _lock_held(path: Path) -> bool:
    try:
        fd = os.open(path, os.O_RDONLY)
    except FileNotFoundError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)
    return False
