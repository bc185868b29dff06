"""Run directories that cannot collide or lie: atomic outputs, a manifest written last, thread
pinning and resumable jobs (used by ``train.py`` / ``evaluate.py``).

* :func:`atomic_path` / :func:`write_json` / :func:`write_text` / :func:`save_figure`: every
  output is written to a temporary file in the same folder and renamed over the final name
  (``os.replace``), so a reader never sees half a file.
* :class:`RunLock` (``.salnet.lock``): one writer per folder. An exclusive ``fcntl`` lock on a
  lock file holding pid, host and start time, taken before anything is written; a second process
  is refused naming the holder; a lock left by a dead process is reported and taken over only
  with ``resume=true``.
* :func:`check_run_dir_allowed`: a checkout (``.git``, ``pyproject.toml``), a home directory or
  ``/`` is never a run folder.
* :func:`prepare_run_dir`: a folder is salnet's only as far as its manifest says: it refuses a
  folder holding any file that no salnet manifest there lists as an output (naming the first
  ones); ``overwrite`` removes only the listed outputs (manifest first) and never an input of
  the run being started (a checkpoint, a map, a mesh).
* :class:`Manifest` (``manifest.json``): config hash, input file hashes, versions, start / end,
  status and every output. It is written ``running`` first, each output is added to it *before*
  the output is created (so an interrupted run's files stay owned), and it is written
  ``finished`` (or ``failed``) at the very end, so a folder without a finished manifest is
  recognisably incomplete. While a run is active, :func:`atomic_path` refuses any path outside
  its folder.
* :func:`finished_with_hash`: a resumed sweep skips jobs whose manifest is finished with the same
  identity (config hash and input file contents, :func:`run_identity`).
* :func:`safe_name`: an untrusted name (a checkpoint's method label, a map or mesh name) made a
  safe file-name component.
* :func:`pinned_threads`: torch *and* numpy / scipy BLAS / OpenMP thread counts (threadpoolctl),
  so the numbers do not depend on the launcher.
* Sweep reading: :func:`collect_results` reads the ``results.json`` records of every complete
  job of a sweep (refusing a sweep that is not whole, see :mod:`salnet.experiments.compare`),
  :func:`write_records_csv` writes records as CSV; the env plug-ins and ``compare`` both use
  them, so neither imports the other.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import fcntl
import hashlib
import json
import logging
import math
import os
import platform
import re
import shutil
import signal
import socket
import sys
import tempfile
import time
import uuid
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

logger = logging.getLogger(__name__)

__all__ = [
    "HYDRA_METADATA",
    "LOCK",
    "MANIFEST",
    "Manifest",
    "RunFolderBusy",
    "RunLock",
    "active_run",
    "atomic_path",
    "check_run_dir_allowed",
    "config_hash",
    "file_digest",
    "finished_with_hash",
    "inspect_run_dir",
    "json_default",
    "pinned_threads",
    "prepare_run_dir",
    "read_manifest",
    "run_id",
    "run_identity",
    "safe_name",
    "save_figure",
    "sigterm_as_exception",
    "write_csv",
    "write_json",
    "write_text",
]

MANIFEST = "manifest.json"
#: the lock file of a run (or sweep) folder (:class:`RunLock`).
LOCK = ".salnet.lock"
#: the metadata salnet writes beside a run's outputs (after the run is accepted), and Hydra's
#: job log: owned by salnet in any run folder.
HYDRA_METADATA = (".hydra/config.yaml", ".hydra/hydra.yaml", ".hydra/overrides.yaml")
_OWN_FILES = {MANIFEST, LOCK, *HYDRA_METADATA, "train.log", "evaluate.log"}
#: markers of a folder that is never a run folder (a checkout).
_FORBIDDEN_MARKERS = (".git", "pyproject.toml")
#: config keys that do not change the results (left out of the config hash).
_UNHASHED = ("overwrite", "resume", "progress", "tags")
_RUN_ID = uuid.uuid4().hex[:6]


def run_id() -> str:
    """A short random id of this process (the ``${salnet_id:}`` resolver of the run dirs)."""
    return _RUN_ID


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


#: permissions of every output: those of a plain ``open(..., "w")`` (0644 with umask 022), not
#: ``mkstemp``'s 0600.
_FILE_MODE = 0o666 & ~_umask()
#: resolved run folder -> the manifest of the run active in it in this process.
_ACTIVE: dict[Path, Manifest] = {}


def _claim(path: Path) -> None:
    """Adds ``path`` to the manifest of the active run it is in (before it is created).

    Raises:
        ValueError: while a run is active, for a path outside every active run folder.
    """
    if not _ACTIVE:
        return
    target = path.resolve()
    for folder, manifest in _ACTIVE.items():
        if target.is_relative_to(folder):
            manifest.claim(target.relative_to(folder).as_posix())
            return
    raise ValueError(
        f"refusing to write {str(path)!r}: outside the run folder "
        f"{' / '.join(repr(str(f)) for f in _ACTIVE)}"
    )


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yields a temporary path beside ``path``; on success it is renamed over ``path``.

    While a run is active (:func:`active_run`), ``path`` must lie inside its folder and is listed
    in its manifest before anything is created; the file gets the mode of a plain
    ``open(..., "w")`` (0644 under umask 022).

    Raises:
        ValueError: for a path outside the active run folder.
    """
    path = Path(path)
    _claim(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{path.name}.", suffix=".tmp" + path.suffix, dir=path.parent
    )
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, _FILE_MODE)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


@contextlib.contextmanager
def active_run(out_dir: str | Path, manifest: Manifest) -> Iterator[None]:
    """While the block runs, every :func:`atomic_path` write must lie inside ``out_dir`` and is
    listed in ``manifest`` first (written to ``out_dir``)."""
    folder = Path(out_dir).resolve()
    manifest.bind(folder)
    _ACTIVE[folder] = manifest
    try:
        yield
    finally:
        _ACTIVE.pop(folder, None)


_UNSAFE = re.compile(r"[^A-Za-z0-9._+-]+")


def safe_name(text: Any, *, max_len: int = 64) -> str:
    """``text`` as one safe file-name component: characters outside ``[A-Za-z0-9._+-]`` become
    ``_``, leading dots and dashes are dropped, and at most ``max_len`` characters are kept; a
    name that had to change gets 8 hex digits of its hash, so distinct names stay distinct.

    Example:
        >>> safe_name("sal_paper")
        'sal_paper'
        >>> safe_name("../../../x")
        '_.._.._x-0274b718'
    """
    raw = str(text)
    name = _UNSAFE.sub("_", raw).lstrip(".-")[:max_len]
    if name != raw or not name:
        name = f"{name or '_'}-{hashlib.sha256(raw.encode('utf-8', 'replace')).hexdigest()[:8]}"
    return name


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


def file_digest(path: str | Path) -> str:
    """SHA-256 (hex) of a file's contents.

    Raises:
        FileNotFoundError: naming the file.
    """
    h = hashlib.sha256()
    with Path(path).open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def run_identity(config_digest: str, inputs: Mapping[str, Mapping[str, Any]]) -> str:
    """The identity of a run (16 hex digits): its :func:`config_hash` and the contents of every
    input file (``inputs``: config key -> ``{"path", "sha256"}``), so an edited map, mesh or
    checkpoint makes another run."""
    text = json.dumps([config_digest, {k: v["sha256"] for k, v in inputs.items()}], sort_keys=True)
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
        kind: ``train`` or ``evaluate``; config_hash: :func:`config_hash`; identity:
        :func:`run_identity` (config and input contents); inputs: config key ->
        ``{"path", "sha256"}`` of every input file; status: ``running``, ``finished`` or
        ``failed``; started / ended: UTC ISO times; versions; error: the exception of a failed
        run; outputs: the files this run wrote (each listed before it is created);
        output_dirs: folders it created whose whole content is its output (TensorBoard);
        summary: a few headline numbers.
    """

    kind: str
    config_hash: str
    identity: str = ""
    inputs: dict[str, dict[str, Any]] = field(default_factory=dict)
    status: str = "running"
    started: str = field(default_factory=_now)
    ended: str | None = None
    versions: dict[str, str] = field(default_factory=_versions)
    command: list[str] = field(default_factory=lambda: list(sys.argv))
    error: str | None = None
    outputs: list[str] = field(default_factory=list)
    output_dirs: list[str] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._dir: Path | None = None

    def bind(self, out_dir: str | Path) -> None:
        """Makes :meth:`claim` rewrite the manifest in ``out_dir``."""
        self._dir = Path(out_dir)

    def to_dict(self) -> dict[str, Any]:
        """The JSON content (public fields only)."""
        return {k: v for k, v in self.__dict__.items() if not k.startswith("_")}

    def write(self, out_dir: str | Path) -> None:
        write_json(Path(out_dir) / MANIFEST, self.to_dict())

    def claim(self, rel: str) -> None:
        """Lists ``rel`` (a path relative to the run folder) as an output, rewriting the
        manifest at once (salnet's own metadata files are implied and not listed)."""
        if rel in _OWN_FILES or rel in self.outputs or self._dir is None:
            return
        self.outputs.append(rel)
        self.write(self._dir)

    def claim_dir(self, rel: str) -> None:
        """Lists the folder ``rel`` (created by this run) as wholly output (e.g. TensorBoard's,
        whose files are written by its own writer)."""
        rel = Path(rel).as_posix()
        if rel not in self.output_dirs and self._dir is not None:
            self.output_dirs.append(rel)
            self.write(self._dir)

    def _existing_outputs(self, out: Path) -> list[str]:
        files = {p for p in self.outputs if (out / p).is_file()}
        for d in self.output_dirs:
            files |= {f.relative_to(out).as_posix() for f in (out / d).rglob("*") if f.is_file()}
        return sorted(files)

    def finish(self, out_dir: str | Path, *, summary: Mapping[str, Any] | None = None) -> None:
        """Marks the run finished (the last file written)."""
        out = Path(out_dir)
        self.outputs = self._existing_outputs(out)
        self.summary = dict(summary or {})
        self.status, self.ended = "finished", _now()
        self.write(out)

    def fail(self, out_dir: str | Path, exc: BaseException) -> None:
        """Marks the run failed; if even that cannot be written (a full or read-only disk), logs
        it, so that the caller re-raises the original error (the manifest then still says
        ``running``: incomplete, re-run by ``resume=true``)."""
        self.status, self.ended, self.error = "failed", _now(), f"{type(exc).__name__}: {exc}"
        try:
            self.write(out_dir)
        except OSError as write_error:
            logger.error("could not mark %s failed (%s)", out_dir, write_error)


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
    """Whether ``run_dir`` holds a finished manifest with identity ``digest``
    (:func:`run_identity`; the config hash for manifests written before identities)."""
    try:
        m = read_manifest(run_dir)
    except ValueError:
        return False
    return bool(
        m
        and m.get("status") == "finished"
        and (m.get("identity") or m.get("config_hash")) == digest
    )


# ------------------------------------------------------------------------------ run folders
def _home_dirs() -> set[Path]:
    homes = {Path.home()}
    with contextlib.suppress(ImportError, KeyError):
        import pwd

        homes |= {Path(p.pw_dir) for p in pwd.getpwall() if p.pw_dir not in ("", "/")}
    return {h.resolve() for h in homes}


def check_run_dir_allowed(out_dir: str | Path, *, what: str = "run folder") -> Path:
    """Refuses a folder that can never be a run (or sweep) folder: ``/``, a home directory, or
    one holding ``.git`` or ``pyproject.toml`` (a checkout, e.g. ``hydra.run.dir=.``).

    Returns:
        ``out_dir`` as a path.

    Raises:
        ValueError: naming the folder, the reason and the fix.
    """
    out = Path(out_dir)
    resolved = out.resolve()
    reason = None
    if resolved == Path(resolved.anchor):
        reason = "it is the filesystem root"
    elif resolved in _home_dirs():
        reason = "it is a home directory"
    else:
        marker = next((m for m in _FORBIDDEN_MARKERS if (resolved / m).exists()), None)
        if marker is not None:
            reason = f"it holds {marker!r} (a source checkout)"
    if reason:
        raise ValueError(
            f"{what} {str(out)!r} refused: {reason}; salnet writes only into a folder of its own, "
            "e.g. hydra.run.dir=outputs/my_run (hydra.sweep.dir=... for a sweep)"
        )
    return out


def _tmp_of(name: str, owned_names: set[str]) -> bool:
    """Whether ``name`` is an :func:`atomic_path` temporary of one of ``owned_names``."""
    return (
        name.startswith(".")
        and ".tmp" in name
        and any(name.startswith(f".{o}.") for o in owned_names)
    )


def inspect_run_dir(out_dir: str | Path) -> tuple[dict[str, Any] | None, list[Path], list[str]]:
    """What a folder holds, by owner.

    Returns:
        ``(manifest, owned, foreign)``: the folder's manifest (``None`` if none), the paths
        salnet wrote there (the manifest's outputs and output folders, its metadata, the lock,
        Hydra's job log and interrupted atomic-write temporaries of those), and the other
        entries relative to the folder (sorted; empty folders included), which salnet never
        touches.

    Raises:
        ValueError: for an unreadable manifest (then nothing in the folder is known to be
            salnet's).
    """
    out = Path(out_dir)
    manifest = read_manifest(out)
    # a manifest is data too: only plain relative paths inside the folder count
    listed = set(_OWN_FILES) | {
        str(x) for x in (manifest or {}).get("outputs") or [] if _plain_relative(x)
    }
    dirs = [str(d) for d in (manifest or {}).get("output_dirs") or [] if _plain_relative(d)]
    owned: list[Path] = []
    foreign: list[str] = []
    by_parent: dict[str, set[str]] = {}
    for x in listed:
        by_parent.setdefault(Path(x).parent.as_posix(), set()).add(Path(x).name)
    for root, subdirs, files in os.walk(out):
        base = Path(root)
        here = base.relative_to(out).as_posix()  # "." at the top
        links = [d for d in subdirs if (base / d).is_symlink()]
        subdirs[:] = sorted(d for d in subdirs if d not in links)
        for name in sorted([*files, *links]):
            rel = name if here == "." else f"{here}/{name}"
            if (
                rel in listed
                or any(rel.startswith(d + "/") for d in dirs)
                or _tmp_of(name, by_parent.get(here, set()))
            ):
                owned.append(base / name)
            else:
                foreign.append(rel)
        if here != "." and not files and not subdirs and not links:
            inside = here in dirs or any(here.startswith(d + "/") for d in dirs)
            if not inside and not any(x.startswith(here + "/") for x in listed):
                foreign.append(here + "/")
    return manifest, owned, sorted(foreign)


def _plain_relative(rel: Any) -> bool:
    """Whether ``rel`` is a relative path without ``..``, ``.``, empty parts or NUL."""
    if not isinstance(rel, str) or not rel or "\0" in rel or rel.startswith("/"):
        return False
    return all(part not in ("", ".", "..") for part in rel.split("/"))


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def prepare_run_dir(
    out_dir: str | Path, *, overwrite: bool = False, inputs: Sequence[str | Path] = ()
) -> Path:
    """Creates ``out_dir`` or makes an old salnet run folder ready for a new run.

    A folder holding anything no salnet manifest there lists as an output (see
    :func:`inspect_run_dir`) is refused, overwrite or not. One holding the outputs of an earlier
    run is refused unless ``overwrite``; then exactly those outputs are removed (the manifest
    first, so an interruption cannot leave a complete-looking mixture) -- but never a file of
    ``inputs`` (the checkpoint, map or mesh the new run reads): that is refused. The lock and
    Hydra's job log of the run being started are kept. Call it holding the folder's
    :class:`RunLock`.

    Raises:
        ValueError: for a forbidden folder (:func:`check_run_dir_allowed`), foreign files (the
            first ones named), an unreadable manifest, or an input that would be removed.
        FileExistsError: for a folder with outputs and ``overwrite=False`` (the message says
            how to proceed).
    """
    out = check_run_dir_allowed(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    try:
        manifest, owned, foreign = inspect_run_dir(out)
    except ValueError as exc:
        raise ValueError(
            f"{exc}: {str(out)!r} cannot be told apart from a folder of someone else's; choose "
            "another hydra.run.dir"
        ) from None
    if foreign:
        names = ", ".join(foreign[:5]) + (
            f" and {len(foreign) - 5} more" if len(foreign) > 5 else ""
        )
        raise ValueError(
            f"run directory {str(out)!r} holds files that are not outputs of a salnet run "
            f"({names}); salnet never removes or mixes them: choose another hydra.run.dir "
            "(or move them away)"
        )
    keep = {LOCK, "train.log", "evaluate.log"}
    old = [p for p in owned if p.relative_to(out).as_posix() not in keep]
    if not old:
        return out
    if not overwrite:
        rels = sorted((p.relative_to(out).as_posix() for p in old), key=lambda r: (r[0] == ".", r))
        names = ", ".join(rels[:6]) + (" ..." if len(rels) > 6 else "")
        raise FileExistsError(
            f"run directory {str(out)!r} already holds outputs ({names}); choose a new "
            "hydra.run.dir, or pass overwrite=true to replace them (resume=true in a sweep "
            "skips finished jobs)"
        )
    for inp in inputs:
        hit = next((p for p in old if _same_file(p, Path(inp))), None)
        if hit is not None:
            raise ValueError(
                f"overwrite=true would remove {str(hit)!r}, an input of this run ({str(inp)!r}); "
                "write the new run into another hydra.run.dir"
            )
    (out / MANIFEST).unlink(missing_ok=True)
    for p in old:
        p.unlink(missing_ok=True)
    dirs = [d for d in (manifest or {}).get("output_dirs") or [] if _plain_relative(d)]
    for d in sorted(dirs, key=len, reverse=True):
        target = out / d
        inside = target.resolve().is_relative_to(out.resolve())
        if inside and target.is_dir() and not target.is_symlink():
            shutil.rmtree(target)
    for root, subdirs, files in os.walk(out, topdown=False):  # folders emptied above
        if Path(root) != out and not files and not subdirs:
            with contextlib.suppress(OSError):
                os.rmdir(root)
    logger.warning("overwrite=true: removed %d old outputs from %s", len(old), out)
    return out


class RunFolderBusy(FileExistsError):
    """A run (or sweep) folder locked by another process, or left locked by a dead one."""


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class RunLock:
    """One writer per folder: an exclusive ``fcntl.flock`` on ``<folder>/.salnet.lock``, which
    holds the owner's pid, host and start time (JSON).

    The kernel drops the lock when its process dies, so a lock file that can be locked but still
    names an owner was left by a process that did not end cleanly: it is reported and taken over
    only with ``take_stale`` (``resume=true``); a clean release removes the file.

    Args:
        folder: the run or sweep folder (created if missing).
        take_stale: take over a lock left by a dead process (with a warning).
        what: the folder's name in messages.
    """

    def __init__(self, folder: str | Path, *, take_stale: bool = False, what: str = "run folder"):
        self.folder, self.take_stale, self.what = Path(folder), take_stale, what
        self.path = self.folder / LOCK
        self._fd: int | None = None

    @staticmethod
    def _read(fd: int) -> dict[str, Any]:
        os.lseek(fd, 0, os.SEEK_SET)
        raw = os.read(fd, 4096)
        try:
            data = json.loads(raw.decode())
        except (UnicodeDecodeError, json.JSONDecodeError):
            return {"raw": raw[:200].decode(errors="replace")} if raw.strip() else {}
        return data if isinstance(data, dict) else {"raw": str(data)[:200]}

    @staticmethod
    def _holder(info: Mapping[str, Any]) -> str:
        if not info:
            return "a process that has not recorded itself yet"
        return f"pid {info.get('pid')} on host {info.get('host')!r} (started {info.get('started')})"

    def acquire(self) -> RunLock:
        """Takes the lock.

        Raises:
            RunFolderBusy: naming the holder, when another process holds it, or it was left by
                a dead process and ``take_stale`` is false, or by a process on another host.
        """
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise ValueError(
                f"{self.what} {str(self.folder)!r} cannot be written ({exc.strerror}); choose a "
                "writable folder"
            ) from None
        os.close(fd)
        for _ in range(20):
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    os.close(fd)
                    raise
                info = self._read(fd)
                os.close(fd)
                raise RunFolderBusy(
                    f"{self.what} {str(self.folder)!r} is in use by {self._holder(info)} "
                    f"(lock {str(self.path)!r}); one process writes into a folder at a time: wait "
                    "for it to end or choose another folder"
                ) from None
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(self.path))
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)  # released and removed meanwhile: lock the new file
        else:  # pragma: no cover - a lock file replaced 20 times in a row
            raise RunFolderBusy(f"{self.what} {str(self.folder)!r}: could not take {self.path}")
        info = self._read(fd)
        if info:
            host = socket.gethostname()
            other_host = info.get("host") not in (None, host)
            alive = (
                not other_host
                and isinstance(info.get("pid"), int)
                and (info["pid"] != os.getpid() and _pid_alive(info["pid"]))
            )
            if other_host or not self.take_stale:
                os.close(fd)
                why = (
                    "on another host, so salnet cannot tell whether it still runs; delete the "
                    "lock file if it does not"
                    if other_host
                    else "which no longer runs (killed?); pass resume=true to take the folder "
                    "over (its finished jobs are kept, the rest re-run)"
                )
                raise RunFolderBusy(
                    f"{self.what} {str(self.folder)!r} was left locked by {self._holder(info)}, "
                    f"{why} (lock {str(self.path)!r})"
                )
            logger.warning(
                "%s %s: taking over the lock left by %s%s (resume=true)",
                self.what,
                self.folder,
                self._holder(info),
                " (the pid is in use by another process now)" if alive else "",
            )
        me = {"pid": os.getpid(), "host": socket.gethostname(), "started": _now()}
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, json.dumps(me).encode())
        self._fd = fd
        return self

    def release(self) -> None:
        """Removes the lock file and drops the lock (idempotent)."""
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            if os.path.samestat(os.fstat(self._fd), os.stat(self.path)):
                os.unlink(self.path)
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> RunLock:  # noqa: PYI034
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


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

        def handler(signum: int, frame: Any) -> None:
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


# ---------------------------------------------------------------------------- sweep reading
#: the method name of the expert reference that ``env=gym`` jobs record next to each method.
EXPERT = "expert"

#: the ``protocol`` keys of the planner (jobs may differ in them with ``compare_planners``).
PLANNER_KEYS = ("planner", "planner_options", "planner_discount")

#: the columns of a records CSV (``results.csv`` of a job, ``comparison.csv`` of a sweep).
CSV_FIELDS = (
    "method",
    "planner",
    "map",
    "noise",
    "mean",
    "stderr",
    "stderr_draws",
    "exact",
    "exact_stderr_draws",
    "plan_seconds",
    "num_trials",
    "noise_draws",
    "edge_weights_clipped",
)


def write_records_csv(path: str | Path, records: Sequence[Mapping[str, Any]]) -> Path:
    """Writes evaluation records with :data:`CSV_FIELDS` columns (missing values left empty)."""
    return write_csv(path, records, CSV_FIELDS)


def job_folders(folder: Path) -> list[Path]:
    """The job folders under ``folder`` (one with ``results.json``, ``manifest.json`` or
    Hydra's ``.hydra/``), sorted; a file stands for its folder."""
    if folder.is_file():
        return [folder.parent]
    marks = {p.parent for name in ("results.json", "manifest.json") for p in folder.rglob(name)}
    marks |= {p.parent for p in folder.rglob(".hydra") if p.is_dir()}
    return sorted(marks)


def expected_jobs(sweep_dir: str | Path) -> int | None:
    """How many jobs the Hydra multirun in ``sweep_dir`` launched (from its ``multirun.yaml``:
    the product of the choice counts of the sweep overrides); ``None`` if it cannot be told."""
    path = Path(sweep_dir) / "multirun.yaml"
    if not path.is_file():
        return None
    try:
        from hydra.core.override_parser.overrides_parser import OverridesParser
        from omegaconf import OmegaConf

        cfg = OmegaConf.load(path)
        merged = {
            k: f"{k}={v}" for k, v in (OmegaConf.select(cfg, "hydra.sweeper.params") or {}).items()
        }
        for text in OmegaConf.select(cfg, "hydra.overrides.task") or []:
            merged[text.split("=", 1)[0]] = text
        count = 1
        for o in OverridesParser.create().parse_overrides(list(merged.values())):
            if o.is_sweep_override():
                count *= len(list(o.sweep_string_iterator()))
        return count
    except Exception:  # noqa: BLE001 - an unusual sweeper: no count, no check
        return None


def job_number(job: Path) -> int | None:
    """``hydra.job.num`` of a Hydra job folder (``None`` for another folder)."""
    try:
        from omegaconf import OmegaConf

        return int(OmegaConf.select(OmegaConf.load(job / ".hydra" / "hydra.yaml"), "hydra.job.num"))
    except Exception:  # noqa: BLE001 - not a Hydra job folder
        return None


def _never_started(folders: Sequence[Path], jobs: Sequence[Path]) -> list[str]:
    """Problems for the jobs of each multirun folder that left no folder at all."""
    problems = []
    for folder in folders:
        n = expected_jobs(folder)
        if n is not None:
            seen = {job_number(j) for j in jobs if j.parent == folder}
            absent = sorted(set(range(n)) - seen)
            if absent:
                problems.append(
                    f"missing: jobs {absent} of the {n} in {folder} have no folder (never started)"
                )
    return problems


@dataclass
class _Job:
    """The records of one readable, finished job."""

    folder: Path
    result: Path
    recs: list[dict[str, Any]]
    keys: list[tuple[Any, Any, Any]]
    protocol: dict[str, Any] | None


@dataclass
class _SweepReader:
    """Accumulates the records of the jobs of a sweep, listing every problem found."""

    compare_planners: bool
    problems: list[str] = field(default_factory=list)
    records: list[dict[str, Any]] = field(default_factory=list)
    owner: dict[tuple[Any, Any, Any], Path] = field(default_factory=dict)
    expert_of: dict[tuple[Any, Any, Any], dict[str, Any]] = field(default_factory=dict)
    horizon_of: dict[str, tuple[Any, Path]] = field(default_factory=dict)
    first_protocol: tuple[Path, dict[str, Any]] | None = None

    def read(self, job: Path) -> None:
        loaded = self._load(job)
        if loaded is None or not self._same_protocol(loaded) or not self._same_horizons(loaded):
            return
        self._accept(loaded)

    def _load(self, job: Path) -> _Job | None:
        try:
            manifest = read_manifest(job)
        except ValueError as exc:
            self.problems.append(f"unreadable: {exc}")
            return None
        result = job / "results.json"
        if not result.is_file():
            self.problems.append(f"missing: {job} has no results.json (interrupted or failed job)")
            return None
        if manifest is not None and manifest.get("status") != "finished":
            self.problems.append(f"incomplete: {job} (manifest status {manifest.get('status')!r})")
            return None
        data = None
        try:
            data = json.loads(result.read_text())
            recs = data["records"] if isinstance(data, dict) else data
            keys = [(r["method"], r["map"], r["noise"]) for r in recs]
        except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError) as exc:
            old_gym = isinstance(data, dict) and "returns" in data and "records" not in data
            hint = (
                "; an env=gym result written before compare read gym runs: re-evaluate it "
                "with evaluate.py"
                if old_gym
                else ""
            )
            self.problems.append(f"unreadable: {result} ({type(exc).__name__}: {exc}){hint}")
            return None
        protocol = data.get("protocol") if isinstance(data, dict) else None
        return _Job(job, result, recs, keys, protocol)

    def _same_protocol(self, job: _Job) -> bool:
        protocol = job.protocol
        if protocol is None:
            return True
        if self.first_protocol is None:
            self.first_protocol = (job.folder, protocol)
            return True
        first, ref = self.first_protocol
        diff = sorted(k for k in {*protocol, *ref} if protocol.get(k) != ref.get(k))
        planners = [k for k in diff if k in PLANNER_KEYS]
        if self.compare_planners:
            diff = [k for k in diff if k not in PLANNER_KEYS]
        if diff and set(diff) <= set(PLANNER_KEYS):
            self.problems.append(
                f"mixed planners: {job.folder} was planned with "
                f"{ {k: protocol.get(k) for k in planners} }, {first} with "
                f"{ {k: ref.get(k) for k in planners} }; pass --compare-planners "
                "(compare_planners=True) to put different planners side by side"
            )
            return False
        if diff:
            self.problems.append(
                f"mixed: {job.folder} was evaluated with another protocol than "
                f"{first} (differs in {diff})"
            )
            return False
        return True

    def _same_horizons(self, job: _Job) -> bool:
        other = next(
            (
                (r["map"], r["horizon"], self.horizon_of[r["map"]])
                for r in job.recs
                if r.get("horizon") is not None
                and self.horizon_of.get(r["map"], (r["horizon"],))[0] != r["horizon"]
            ),
            None,
        )
        if other is not None:
            self.problems.append(
                f"mixed: {job.folder} evaluated {other[0]} over horizon {other[1]}, "
                f"{other[2][1]} over {other[2][0]} (set the same env.eval.horizon)"
            )
            return False
        return True

    def _accept(self, job: _Job) -> None:
        # the expert reference (env=gym) is written by every job of a map: one copy is kept,
        # and copies that differ are a protocol mismatch, not a duplicate job
        keys, recs = job.keys, job.recs
        same_expert = {
            k
            for k, r in zip(keys, recs, strict=False)
            if k[0] == EXPERT and k in self.expert_of and self.expert_of[k] == r
        }
        differ = [
            k for k in keys if k[0] == EXPERT and k in self.expert_of and k not in same_expert
        ]
        if differ:
            self.problems.append(
                f"mixed: the expert of {differ[0][1]} in {job.folder} differs from that in "
                f"{self.owner[differ[0]]} (another environment version or evaluation)"
            )
            return
        recs = [r for k, r in zip(keys, recs, strict=False) if k not in same_expert]
        keys = [k for k in keys if k not in same_expert]
        clash = sorted({str(self.owner[k]) for k in keys if k in self.owner})
        if clash:
            self.problems.append(
                f"duplicated: {job.folder} repeats cells of {clash} (same method, map and "
                "noise level; pass one run per method)"
            )
            return
        self.owner.update(dict.fromkeys(keys, job.folder))
        self.expert_of.update({k: r for k, r in zip(keys, recs, strict=False) if k[0] == EXPERT})
        for r in recs:
            if r.get("horizon") is not None:
                self.horizon_of.setdefault(r["map"], (r["horizon"], job.folder))
        planner = (job.protocol or {}).get("planner")
        self.records += [{**r, "planner": planner} if planner is not None else r for r in recs]
        logger.info("compare: read %s", job.result)


def collect_results(
    folders: Iterable[str | Path], *, allow_incomplete: bool = False, compare_planners: bool = False
) -> list[dict[str, Any]]:
    """All records of every complete job under ``folders`` (recursively), in path order, each
    with the ``planner`` of its job's protocol.

    Jobs must share one protocol, the planner included (name, options, discount), unless
    ``compare_planners``, which lets them differ in the planner only.

    Raises:
        FileNotFoundError: if a folder does not exist or none holds a job.
        ValueError: listing missing / incomplete / duplicated jobs and unreadable files (unless
            ``allow_incomplete``, which logs them as a warning and skips those jobs).
    """
    roots = [Path(f) for f in folders]
    jobs: list[Path] = []
    for folder in roots:
        if not folder.exists():
            raise FileNotFoundError(f"compare: no such folder {str(folder)!r}")
        jobs += job_folders(folder)
    if not jobs:
        raise FileNotFoundError(
            f"compare: no job folders (results.json) under {[str(f) for f in roots]}"
        )
    reader = _SweepReader(compare_planners, problems=_never_started(roots, jobs))
    for job in jobs:
        reader.read(job)
    if reader.problems:
        text = "compare: the sweep is not whole:\n  " + "\n  ".join(reader.problems)
        if not allow_incomplete:
            raise ValueError(
                text + "\n(re-run the missing jobs, e.g. with resume=true, or pass "
                "--allow-incomplete to compare the complete ones only)"
            )
        logger.warning("%s\nusing the %d complete jobs only", text, len({*reader.owner.values()}))
    if not reader.records:
        raise ValueError("compare: no complete job to compare")
    return reader.records
