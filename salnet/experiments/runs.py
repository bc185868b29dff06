"""Run directories that cannot collide or lie: atomic outputs, a manifest written last, thread
pinning and resumable jobs (used by ``train.py`` / ``evaluate.py``).

* :func:`atomic_path` / :func:`write_json` / :func:`write_text` / :func:`save_figure`: every
  output is written to a temporary file in the same folder and renamed over the final name
  (``os.replace``), so a reader never sees half a file.
* :func:`prepare_run_dir`: refuses a run directory that already holds outputs unless
  ``overwrite`` (the old outputs are then removed, manifest first).
* :class:`Manifest` (``manifest.json``): config hash, versions, start / end, status. It is
  written ``running`` at the start and ``finished`` (or ``failed``) at the very end, so a folder
  without a finished manifest is recognisably incomplete.
* :func:`finished_with_hash`: a resumed sweep skips jobs whose manifest is finished with the same
  config hash.
* :func:`pinned_threads`: torch *and* numpy / scipy BLAS / OpenMP thread counts (threadpoolctl),
  so the numbers do not depend on the launcher.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import json
import logging
import math
import os
import platform
import signal
import sys
import tempfile
import time
import uuid
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

logger = logging.getLogger(__name__)

__all__ = [
    "MANIFEST",
    "Manifest",
    "atomic_path",
    "config_hash",
    "finished_with_hash",
    "json_default",
    "pinned_threads",
    "prepare_run_dir",
    "read_manifest",
    "run_id",
    "save_figure",
    "sigterm_as_exception",
    "write_csv",
    "write_json",
    "write_text",
]

MANIFEST = "manifest.json"
#: files a run directory may hold before the run starts (Hydra's own).
_HYDRA_FILES = {".hydra", "train.log", "evaluate.log", "multirun.yaml"}
#: config keys that do not change the results (left out of the config hash).
_UNHASHED = ("overwrite", "resume", "progress", "tags")
_RUN_ID = uuid.uuid4().hex[:6]


def run_id() -> str:
    """A short random id of this process (the ``${salnet_id:}`` resolver of the run dirs)."""
    return _RUN_ID


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yields a temporary path beside ``path``; on success it is renamed over ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{path.name}.", suffix=".tmp" + path.suffix, dir=path.parent
    )
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def json_default(x: Any) -> Any:
    """``json.dumps(default=...)`` for numpy scalars / arrays and paths."""
    import numpy as np

    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def write_text(path: str | Path, text: str) -> Path:
    """Writes ``text`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json(path: str | Path, obj: Any, *, indent: int = 2) -> Path:
    """Writes ``obj`` as JSON atomically (numpy values converted)."""
    return write_text(path, json.dumps(obj, indent=indent, default=json_default))


def write_csv(
    path: str | Path, rows: Sequence[Mapping[str, Any]], fieldnames: Sequence[str] | None = None
) -> Path:
    """Writes dict rows as CSV atomically: columns ``fieldnames`` (default: the first row's keys;
    other keys ignored, missing values left empty); a header-less empty file for no rows without
    ``fieldnames``."""
    names = list(fieldnames) if fieldnames is not None else (list(rows[0]) if rows else [])
    with atomic_path(path) as tmp, tmp.open("w", newline="") as fh:
        if names:
            w = csv.DictWriter(fh, fieldnames=names, extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)
    return Path(path)


def save_figure(fig: Any, path: str | Path, **kwargs: Any) -> Path:
    """``fig.savefig`` atomically (the format from ``path``'s suffix)."""
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", **kwargs)
    return path


def _clean(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {str(k): _clean(v) for k, v in obj.items() if k not in _UNHASHED}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return repr(obj)
    return obj


def config_hash(config: Mapping[str, Any]) -> str:
    """SHA-256 (16 hex digits) of the config without the keys that do not change results."""
    text = json.dumps(_clean(config), sort_keys=True, default=json_default)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _versions() -> dict[str, str]:
    import numpy
    import scipy
    import torch

    try:
        from importlib.metadata import PackageNotFoundError, version

        salnet_version = version("salnet")
    except PackageNotFoundError:  # not installed (run from a checkout)
        salnet_version = "checkout"
    return {
        "salnet": salnet_version,
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
    }


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="microseconds")


@dataclass
class Manifest:
    """``manifest.json`` of one run (see the module docstring).

    Attributes:
        kind: ``train`` or ``evaluate``; config_hash: :func:`config_hash`; status: ``running``,
        ``finished`` or ``failed``; started / ended: UTC ISO times; versions; error: the
        exception of a failed run; outputs: files written; summary: a few headline numbers.
    """

    kind: str
    config_hash: str
    status: str = "running"
    started: str = field(default_factory=_now)
    ended: str | None = None
    versions: dict[str, str] = field(default_factory=_versions)
    command: list[str] = field(default_factory=lambda: list(sys.argv))
    error: str | None = None
    outputs: list[str] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)

    def write(self, out_dir: str | Path) -> None:
        write_json(Path(out_dir) / MANIFEST, self.__dict__)

    def finish(self, out_dir: str | Path, *, summary: Mapping[str, Any] | None = None) -> None:
        """Marks the run finished (the last file written)."""
        out = Path(out_dir)
        self.outputs = sorted(
            str(p.relative_to(out))
            for p in out.rglob("*")
            if p.is_file() and p.name != MANIFEST and not p.name.startswith(".")
        )
        self.summary = dict(summary or {})
        self.status, self.ended = "finished", _now()
        self.write(out)

    def fail(self, out_dir: str | Path, exc: BaseException) -> None:
        self.status, self.ended, self.error = "failed", _now(), f"{type(exc).__name__}: {exc}"
        self.write(out_dir)


def read_manifest(run_dir: str | Path) -> dict[str, Any] | None:
    """The manifest of ``run_dir`` (``None`` when absent).

    Raises:
        ValueError: naming the file, when it exists but is not readable JSON.
    """
    path = Path(run_dir) / MANIFEST
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{str(path)!r}: not a readable manifest ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{str(path)!r}: not a readable manifest (a {type(data).__name__})")  # noqa: TRY004
    return data


def finished_with_hash(run_dir: str | Path, digest: str) -> bool:
    """Whether ``run_dir`` holds a finished manifest with config hash ``digest``."""
    try:
        m = read_manifest(run_dir)
    except ValueError:
        return False
    return bool(m and m.get("status") == "finished" and m.get("config_hash") == digest)


def prepare_run_dir(out_dir: str | Path, *, overwrite: bool = False) -> Path:
    """Creates ``out_dir``; refuses one that already holds outputs unless ``overwrite``.

    With ``overwrite`` the old outputs (everything but Hydra's own files) are removed, the
    manifest first, so an interruption cannot leave a complete-looking mixture.

    Raises:
        FileExistsError: for a directory with outputs and ``overwrite=False`` (the message says
            how to proceed).
    """
    import shutil

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    old = sorted(p for p in out.iterdir() if p.name not in _HYDRA_FILES)
    if not old:
        return out
    if not overwrite:
        names = ", ".join(p.name for p in old[:6]) + (" ..." if len(old) > 6 else "")
        raise FileExistsError(
            f"run directory {str(out)!r} already holds outputs ({names}); choose a new "
            "hydra.run.dir, or pass overwrite=true to replace them (resume=true in a sweep "
            "skips finished jobs)"
        )
    manifest = out / MANIFEST
    if manifest.exists():
        manifest.unlink()
    for p in old:
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()
    logger.warning("overwrite=true: removed %d old outputs from %s", len(old), out)
    return out


@contextlib.contextmanager
def pinned_threads(threads: int) -> Iterator[None]:
    """Limits torch and every BLAS / OpenMP pool of numpy / scipy to ``threads`` threads."""
    import torch
    from threadpoolctl import threadpool_limits

    before = torch.get_num_threads()
    torch.set_num_threads(int(threads))
    try:
        with threadpool_limits(limits=int(threads)):
            yield
    finally:
        torch.set_num_threads(before)


class Terminated(KeyboardInterrupt):
    """Raised in the main thread on SIGTERM (so ``finally`` blocks and the manifest run)."""


@contextlib.contextmanager
def sigterm_as_exception() -> Iterator[None]:
    """Turns SIGTERM into :class:`Terminated` while the block runs (main thread only)."""
    try:
        previous = signal.getsignal(signal.SIGTERM)

        def handler(signum, frame):
            raise Terminated(f"terminated by signal {signum}")

        signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread (e.g. some launchers): leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def elapsed(t0: float) -> float:
    return time.perf_counter() - t0
