"""What ``train.py`` and ``evaluate.py`` do, on typed configs (no Hydra, no ``DictConfig``).

:func:`run_train` and :func:`run_evaluate` are the same for every env: look the env plug-in up
(:mod:`salnet.experiments.registry`), validate *everything* at start-up (config values, env
settings, method, planner built with ``make_planner``, checkpoints readable), then train /
evaluate through the plug-in, writing every output atomically and the manifest last
(:mod:`salnet.experiments.runs`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import re
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from salnet.experiments.registry import ENVS, ExperimentEnv, get_env
from salnet.experiments.runs import (
    Manifest,
    RunLock,
    active_run,
    check_run_dir_allowed,
    config_hash,
    file_digest,
    finished_with_hash,
    pinned_threads,
    prepare_run_dir,
    read_manifest,
    run_identity,
    sigterm_as_exception,
    write_json,
    write_text,
)
from salnet.experiments.schema import (
    EvaluateConfig,
    LoggerConfig,
    RunConfig,
    TrainConfig,
    check_finite_fields,
    check_subdir,
    walk_values,
)
from salnet.planning.planners import Planner

logger = logging.getLogger(__name__)

__all__ = [
    "add_checkpoint_env",
    "build_planner",
    "check_config",
    "check_run_device",
    "check_subdir",
    "checkpoint_env_overrides",
    "make_writer",
    "run_evaluate",
    "run_train",
    "user_errors",
]


@contextlib.contextmanager
def user_errors(script: str) -> Iterator[None]:
    """A single run (not a multirun job) that fails on bad input (``ValueError``, ``TypeError``,
    ``FileNotFoundError``: every setting, file and weight vector is checked at start-up) or is
    refused its run folder (``FileExistsError``: outputs there, a lock held) ends with
    ``<script>: error: <message>`` on stderr and exit status 1, without a traceback;
    ``HYDRA_FULL_ERROR=1`` re-raises for the full stack trace."""
    try:
        yield
    except (ValueError, TypeError, FileNotFoundError, FileExistsError) as exc:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode

        if os.environ.get("HYDRA_FULL_ERROR") == "1" or HydraConfig.get().mode != RunMode.RUN:
            raise
        sys.exit(f"{script}: error: {exc}\n(HYDRA_FULL_ERROR=1 for the stack trace)")


def make_writer(cfg: LoggerConfig, output_dir: str | Path) -> Any:
    """A SummaryWriter in ``output_dir / cfg.subdir`` (``None`` for ``logger=none``; the name
    and folder are checked by :class:`~salnet.experiments.schema.LoggerConfig`)."""
    if cfg.name == "none":
        return None
    from torch.utils.tensorboard import SummaryWriter

    return SummaryWriter(log_dir=str(Path(output_dir) / cfg.subdir))


def check_config(cfg: RunConfig) -> ExperimentEnv:
    """Start-up validation of a whole run config; returns the env plug-in.

    The config dataclasses check their own values when built (``__post_init__``: every number
    finite, counts positive, names known; :mod:`salnet.experiments.schema`). What is left
    needs the env plug-in: module targets importable, the env's own start-up checks
    (:meth:`~salnet.experiments.registry.ExperimentEnv.validate`: files exist, meshes load) and
    the method supported by the env
    (:meth:`~salnet.experiments.registry.ExperimentEnv.check_method`).

    Raises:
        ValueError: naming the first bad setting.
    """
    for tag in cfg.tags:  # a renamed config keeps its old name with a tag saying so
        if str(tag).startswith("deprecated:"):
            logger.warning("deprecated config name: %s", str(tag).removeprefix("deprecated:"))
    check_finite_fields(cfg.env, "env.")  # (a plug-in config that does not check itself)
    env = get_env(cfg.env)
    env.device = check_run_device(cfg, env)
    method = None
    if isinstance(cfg, TrainConfig):
        from salnet.experiments.modules import check_method_modules

        method = cfg.method.name
        check_method_modules(cfg.method, env)
    if method is not None:  # the learner first (cheap), then the env's resources
        env.check_method(method)
    env.validate()
    return env


def check_run_device(cfg: RunConfig, env: ExperimentEnv) -> str:
    """The run's ``device`` (``cfg.device``, its spelling checked by the schema), usable here.

    Raises:
        ValueError: naming ``device``: CUDA asked for but not available, ``evaluate.py`` (it
            plans and evaluates on the CPU) or an env that does not learn on that device
            (:attr:`~salnet.experiments.registry.ExperimentEnv.devices`).
    """
    device = cfg.device
    if device == "cpu":
        return device
    import torch

    if not torch.cuda.is_available():
        raise ValueError(
            f"device={device}: CUDA is not available here (torch.cuda.is_available() is "
            "False); use device=cpu (the default)"
        )
    if not isinstance(cfg, TrainConfig):
        raise ValueError(  # noqa: TRY004 (a config value, not a type error)
            f"device={device}: evaluate.py plans and evaluates on the CPU (the planners are "
            "CPU code); the device key applies to learning: train.py device=cuda"
        )
    if device.split(":")[0] not in env.devices:
        raise ValueError(
            f"device={device}: env={env.name} learns on {list(env.devices)} only; use device=cpu"
        )
    return device


def input_files(env: ExperimentEnv, cfg: RunConfig) -> dict[str, Path]:
    """Every input file of a run: each config value naming an existing file (maps, meshes,
    checkpoints, ...) and the files the env reads beside them
    (:meth:`~salnet.experiments.registry.ExperimentEnv.input_files`, e.g. mesh labels)."""
    found: dict[str, Path] = {}
    for key, value in walk_values(cfg):
        if (
            isinstance(value, str)
            and value
            and not key.startswith(("label", "tags"))
            and "\0" not in value
        ):
            with contextlib.suppress(OSError, ValueError):
                if Path(value).is_file():
                    found[key] = Path(value)
    found.update(env.input_files())
    return found


def _hash_inputs(files: Mapping[str, Path]) -> dict[str, dict[str, Any]]:
    return {k: {"path": str(p), "sha256": file_digest(p)} for k, p in sorted(files.items())}


def build_planner(env: ExperimentEnv, cfg: RunConfig) -> Planner:
    """The env's planner of ``cfg.planner`` (:meth:`ExperimentEnv.make_planner`); the planner
    constructors check every option, so a bad one fails here, at start-up.

    Raises:
        ValueError: naming ``planner.name`` (and the env's planner it stands for) and
            ``planner.options``, with the constructor's message.
    """
    try:
        return env.make_planner(cfg.planner)
    except (ValueError, TypeError, KeyError) as exc:
        name = env.planner_name(cfg.planner)
        resolved = f" (the env's {name!r})" if name != cfg.planner.name else ""
        raise ValueError(
            f"planner (planner.name={cfg.planner.name!r}{resolved}, planner.options="
            f"{dict(cfg.planner.options)}): {exc}"
        ) from None


def _divergence_hint(cfg: TrainConfig) -> str:
    """The settings most likely responsible for a diverged fit (extreme magnitudes first)."""
    suspects = [
        (k, v)
        for k, v in walk_values(cfg)
        if isinstance(v, (int, float))
        and not isinstance(v, bool)
        and (abs(v) > 1e6 or 0 < abs(v) < 1e-9)
        and not k.startswith(("trainer.tol", "seed", "env.eval."))
    ]
    if suspects:
        return ", ".join(f"{k}={v!r}" for k, v in suspects)
    return f"method.l2={cfg.method.l2!r} (try a larger prior) or trainer.max_iter"


def _skip(cfg: RunConfig, out: Path, identity: str, inputs: Mapping[str, Any]) -> Any:
    """With ``resume`` (called holding the folder's lock): the stored summary of a job finished
    with the same identity (config and input contents: skip it). A job finished with the same
    config but changed input files is re-run (the changed files logged); one finished with
    *another* config is refused unless ``overwrite``. Returns the summary, ``"rerun"`` or
    ``None``."""
    if not cfg.resume:
        return None
    if finished_with_hash(out, identity):
        logger.info("resume=true: %s is finished with the same config and inputs, skipped", out)
        return dict((read_manifest(out) or {}).get("summary") or {})
    try:
        old = read_manifest(out)
    except ValueError:
        old = None
    if not old or old.get("status") != "finished":
        return "rerun" if old else None
    digest = config_hash(dataclasses.asdict(cfg))
    if old.get("config_hash") == digest:
        before = old.get("inputs") or {}
        changed = sorted(
            k
            for k in {*before, *inputs}
            if (before.get(k) or {}).get("sha256") != (inputs.get(k) or {}).get("sha256")
        ) or ["(inputs not recorded)"]
        logger.warning(
            "resume=true: %s was finished with other input files (%s changed): re-running it",
            out,
            ", ".join(changed),
        )
        return "rerun"
    if not cfg.overwrite:
        raise FileExistsError(
            f"resume=true: {str(out)!r} holds a finished run of another config "
            f"(hash {old.get('config_hash')} != {digest}); pass overwrite=true "
            "to replace it"
        )
    return None


def _run(
    kind: str,
    cfg: RunConfig,
    output_dir: str | Path,
    body: Body,
    *,
    metadata: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """Validates, takes the run folder's lock, decides skip / refuse / overwrite, then runs
    ``body`` with every write confined to the folder and listed in the manifest; ``metadata``
    (relative path -> text, e.g. Hydra's ``.hydra/*.yaml``) is written only once the run is
    accepted."""
    out = Path(output_dir)
    config = dataclasses.asdict(cfg)
    digest = config_hash(config)
    env = check_config(cfg)
    planner = build_planner(env, cfg)
    inputs = _hash_inputs(input_files(env, cfg))
    identity = run_identity(digest, inputs)
    check_run_dir_allowed(out)
    lock = RunLock(out, take_stale=cfg.resume).acquire()
    try:
        skipped = _skip(cfg, out, identity, inputs)
        if isinstance(skipped, dict):
            return skipped
        prepare_run_dir(
            out,
            overwrite=cfg.overwrite or skipped == "rerun",
            inputs=[v["path"] for v in inputs.values()],
        )
        manifest = Manifest(kind=kind, config_hash=digest, identity=identity, inputs=inputs)
        with active_run(out, manifest):
            manifest.write(out)
            summary = _body(cfg, env, planner, out, manifest, body, config, metadata)
            manifest.finish(out, summary=summary)
    finally:
        lock.release()
    logger.info("%s outputs: %s", kind, out.resolve())
    return summary


#: what :func:`run_train` / :func:`run_evaluate` run inside the accepted run folder:
#: ``body(env, planner, out_dir, writer, config) -> summary``.
Body = Callable[[ExperimentEnv, Planner, Path, Any, dict[str, Any]], dict[str, Any]]


def _body(
    cfg: RunConfig,
    env: ExperimentEnv,
    planner: Planner,
    out: Path,
    manifest: Manifest,
    body: Body,
    config: dict[str, Any],
    metadata: Mapping[str, str] | None,
) -> dict[str, Any]:
    writer = None
    try:
        with sigterm_as_exception(), pinned_threads(cfg.threads):
            for rel, text in (metadata or {}).items():
                write_text(out / rel, text)
            if cfg.logger.name != "none":
                manifest.claim_dir(cfg.logger.subdir)
            writer = make_writer(cfg.logger, out)
            if writer is not None:
                from omegaconf import OmegaConf

                writer.add_text("config", "```\n" + OmegaConf.to_yaml(config) + "\n```")
            return body(env, planner, out, writer, config)
    except BaseException as exc:
        manifest.fail(out, exc)
        raise
    finally:
        if writer is not None:
            writer.close()


def run_train(
    cfg: TrainConfig, output_dir: str | Path, *, metadata: Mapping[str, str] | None = None
) -> dict[str, Any]:
    """Validates, trains, saves ``checkpoint.pt`` and ``metrics.json`` into ``output_dir`` (and
    evaluates there with ``evaluate_after``); returns the metrics. ``metadata``: files (relative
    path -> text) written into ``output_dir`` once the run is accepted (the entry script's
    ``.hydra/*.yaml``)."""

    def body(
        env: ExperimentEnv, planner: Planner, out: Path, writer: Any, config: dict[str, Any]
    ) -> dict[str, Any]:
        t0 = time.perf_counter()
        try:
            model, metrics = env.train(
                method=cfg.method,
                trainer=cfg.trainer,
                planner=planner,
                seed=cfg.seed,
                out_dir=out,
                writer=writer,
            )
        except (ValueError, RuntimeError) as exc:
            text = str(exc)
            if "nan" in text.lower() or "inf" in text.lower() or "finite" in text.lower():
                raise ValueError(
                    f"training diverged ({text}); likely setting: {_divergence_hint(cfg)}"
                ) from exc
            raise
        _check_finite_model(model, cfg)
        metrics["run_seconds"] = time.perf_counter() - t0
        metrics["device"] = cfg.device
        env.save(out / "checkpoint.pt", model, config=config)
        if cfg.evaluate_after:
            metrics.update(
                env.evaluate(
                    {cfg.label or cfg.method.name: model},
                    planner=planner,
                    seed=cfg.seed,
                    out_dir=out,
                    writer=writer,
                    progress=cfg.trainer.progress,
                )
            )
        write_json(out / "metrics.json", metrics)
        logger.info("metrics: %s", metrics)
        return metrics

    return _run("train", cfg, output_dir, body, metadata=metadata)


def _check_finite_model(model: Any, cfg: TrainConfig) -> None:
    import torch

    inner = getattr(model, "model", model)  # grasp models wrap a LearnedModel
    params = list(inner.parameters()) if hasattr(inner, "parameters") else []
    if any(not bool(torch.isfinite(p).all()) for p in params):
        raise ValueError(
            f"training diverged (non-finite weights); likely setting: {_divergence_hint(cfg)}"
        )


def _hydra_value(value: Any) -> str:
    """``value`` in Hydra's override grammar, parsing back to the same value and type (a
    string that would read as a number, bool or null is quoted)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, Mapping):
        return "{" + ",".join(f"{k}:{_hydra_value(x)}" for k, x in value.items()) + "}"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_hydra_value(x) for x in value) + "]"
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    s, parser = str(value), OverridesParser.create()
    candidates = (
        s,
        "'" + s.replace("'", "\\'") + "'",
        "'" + s.replace("\\", "\\\\").replace("'", "\\'") + "'",
    )

    def reads_back(cand: str) -> bool:
        try:
            back = parser.parse_override(f"k={cand}").value()
        except HydraException:
            return False
        return isinstance(back, str) and back == s

    return next((c for c in candidates if reads_back(c)), candidates[-1])


def hydra_override(key: str, value: Any, *, prefix: str = "") -> str:
    """``key=value`` in Hydra's override grammar (``prefix`` ``+`` / ``++`` / ``~``), shell-quoted
    where needed; the value parses back to itself (type included).

    Example:
        >>> hydra_override("env.id", "Taxi-v3")
        'env.id=Taxi-v3'
        >>> hydra_override("env.make_kwargs.map_name", "8x8", prefix="++")
        '++env.make_kwargs.map_name=8x8'
        >>> hydra_override("env.make_kwargs.is_slippery", None, prefix="~")  # quoted: ~user
        "'~env.make_kwargs.is_slippery'"
        >>> _hydra_value("10"), _hydra_value(10)  # the string stays a string
        ("'10'", '10')
    """
    import shlex

    if prefix == "~":
        return shlex.quote(f"~{key}")
    return shlex.quote(f"{prefix}{key}={_hydra_value(value)}")


def overrides_to_match(key: str, wanted: Any, current: Any, *, top: bool = True) -> list[str]:
    """The overrides that turn ``current`` into ``wanted`` at config ``key``: a plain
    ``key=value`` for a field, and inside a mapping (e.g. ``env.make_kwargs``, a typed ``dict``
    that takes new keys only with ``++``) ``++key.k=v`` per differing entry and ``~key.k`` per
    extra one (Hydra merges a mapping override into the old one, so it cannot drop keys)."""
    if wanted == current:
        return []
    if isinstance(wanted, Mapping) and isinstance(current, Mapping):
        out = [hydra_override(f"{key}.{k}", None, prefix="~") for k in current if k not in wanted]
        for k, v in wanted.items():
            if k not in current:
                out.append(hydra_override(f"{key}.{k}", v, prefix="++"))
            else:
                out += overrides_to_match(f"{key}.{k}", v, current[k], top=False)
        return out
    return [hydra_override(key, wanted, prefix="" if top else "++")]


def _stored_env(path: str | Path) -> tuple[str, Mapping[str, Any] | None]:
    from salnet.experiments.checkpoint import read_checkpoint

    payload = read_checkpoint(path)
    stored = (payload.get("config") or {}).get("env")
    return payload["env"], stored if isinstance(stored, Mapping) else None


def _stored_task_overrides(trained_on: str, stored: Mapping[str, Any] | None) -> list[str]:
    """``env=<trained_on>`` and the ``env.*`` overrides of the task keys that differ from that
    env's defaults: the command-line settings that evaluate a checkpoint on its own task."""
    fix = [f"env={trained_on}"]
    plugin = ENVS.get(trained_on)
    if stored is not None and plugin is not None:
        defaults = dataclasses.asdict(plugin.Config(name=trained_on))
        for k in plugin.task_keys:
            if k in stored:
                fix += overrides_to_match(f"env.{k}", stored[k], defaults.get(k))
    return fix


_CHOICE = re.compile(r"^(\+\+|\+|~)?(env|experiment)(=|$)")


def _override_key(arg: str) -> str:
    return arg.partition("=")[0].lstrip("+~")


def checkpoint_env_overrides(args: Sequence[str]) -> list[str]:
    """The overrides that make ``evaluate.py checkpoint=PATH`` evaluate a checkpoint on the env
    and task it was trained on when the command line does not choose the env.

    ``args`` are the command-line overrides. The result is ``env=<the checkpoint's env>`` and
    the ``env.<task key>`` overrides of the task settings it was trained with, except the task
    keys the command line sets itself (``env.make_kwargs.is_slippery=false``: the user's
    setting stays, and :func:`check_checkpoint_tasks` compares it with the checkpoint's).
    Other ``env.*`` settings (``env.eval.episodes=400``) apply on top. Nothing is inferred
    (``[]``) when an argument chooses the env or an experiment (``env=...``,
    ``experiment=...``, which may set it), when no single ``checkpoint=`` /
    ``checkpoints=[...]`` value is given (e.g. a multirun sweep over checkpoints), when a file
    cannot be read (the normal start-up error names it), or when the checkpoints come from
    different tasks (refused later, with the overrides for each). A checkpoint saved outside
    ``train.py`` (no stored run config) gives ``env=<its env>`` only.
    """
    if any(_CHOICE.match(a) for a in args):
        return []
    paths: list[str] = []
    for a in args:
        key, sep, value = a.partition("=")
        key = key.lstrip("+")
        if not sep or key not in ("checkpoint", "checkpoints"):
            continue
        if key == "checkpoint":
            if "," in value:  # a sweep: each job may differ
                return []
            paths.append(value)
        else:
            paths += [v.strip().strip("'\"") for v in value.strip("[]").split(",") if v.strip()]
    if not paths:
        return []
    found = set()
    for path in paths:
        try:
            trained_on, stored = _stored_env(path)
        except (OSError, ValueError):
            return []
        found.add(tuple(_stored_task_overrides(trained_on, stored)))
    if len(found) != 1:
        return []
    given = [_override_key(a) for a in args if _override_key(a).startswith("env.")]

    def chosen(override: str) -> bool:
        key = _override_key(override)
        return any(g == key or g.startswith(key + ".") or key.startswith(g + ".") for g in given)

    choice, *task = found.pop()
    return [choice, *(o for o in task if not chosen(o))]


def add_checkpoint_env(script: str, argv: list[str] | None = None) -> list[str]:
    """Appends :func:`checkpoint_env_overrides` of the command line to ``argv`` (default
    ``sys.argv``, before Hydra parses it) and prints them (``<script>: from the checkpoint:
    ...``); returns them."""
    args = sys.argv if argv is None else argv
    inferred = checkpoint_env_overrides(args[1:])
    if inferred:
        print(f"{script}: from the checkpoint: {' '.join(inferred)}")
        args += inferred
    return inferred


def check_checkpoint_tasks(
    paths: Sequence[str | Path], env_config: Any, *, allow_mismatch: bool = False
) -> dict[str, list[str]]:
    """Checks that every checkpoint of ``paths`` was trained on the env and task of
    ``env_config`` (and all on the same task).

    The env must be the same; the :attr:`~salnet.experiments.registry.ExperimentEnv.task_keys`
    of the env must equal the values stored with each checkpoint. A checkpoint written without
    its run config (saved outside ``train.py``) cannot be compared: a warning says so.

    Returns:
        ``{path: [one line per differing task setting]}`` for the checkpoints that differ (only
        when ``allow_mismatch``).

    Raises:
        ValueError: for another env, checkpoints of different tasks, or differing task
            settings unless ``allow_mismatch``; the message lists each setting as trained and
            as given, and the overrides that match the checkpoint.
    """
    keys = type(get_env(env_config)).task_keys
    current = dataclasses.asdict(env_config)
    tasks: dict[str, dict[str, Any]] = {}
    for path in paths:
        trained_on, stored = _stored_env(path)
        if trained_on != env_config.name:
            fix = _stored_task_overrides(trained_on, stored)
            raise ValueError(
                f"checkpoint {str(path)!r} was trained on env={trained_on}, not "
                f"env={env_config.name}; evaluate it with {' '.join(fix)}"
                + ("" if stored is not None else " and the env.* settings it was trained with")
            )
        if keys and stored is None:
            logger.warning(
                "checkpoint %r has no stored run config (saved outside train.py?): its task "
                "settings (%s) cannot be checked against this run's",
                str(path),
                ", ".join(f"env.{k}" for k in keys),
            )
        elif keys and stored is not None:
            tasks[str(path)] = {k: stored[k] for k in keys if k in stored}
    found: dict[str, list[str]] = {}
    for path, task in tasks.items():
        diff = [k for k, v in task.items() if v != current.get(k)]
        if not diff:
            continue
        lines = [f"env.{k}: trained with {task[k]!r}, given {current.get(k)!r}" for k in diff]
        fix = [o for k in diff for o in overrides_to_match(f"env.{k}", task[k], current.get(k))]
        msg = (
            f"checkpoint {path!r} was trained on another task ({'; '.join(lines)}); "
            f"evaluate it on its own task with {' '.join(fix)}, or on this one with "
            "allow_env_mismatch=true"
        )
        if len({repr(t) for t in tasks.values()}) > 1:
            msg += " (the checkpoints come from different tasks: evaluate them in separate runs)"
        if not allow_mismatch:
            raise ValueError(msg)
        logger.warning("%s (allow_env_mismatch=true: evaluating anyway)", msg)
        found[path] = lines
    return found


def run_evaluate(
    cfg: EvaluateConfig, output_dir: str | Path, *, metadata: Mapping[str, str] | None = None
) -> dict[str, Any]:
    """Validates, loads ``checkpoint`` / ``checkpoints`` (or the env's untrained models, e.g.
    ``weights.reward``), evaluates them with the env's protocol into ``output_dir``
    (``metadata``: see :func:`run_train`)."""
    paths = [*cfg.checkpoints, *([cfg.checkpoint] if cfg.checkpoint else [])]
    if paths and cfg.weights.reward is not None:
        raise ValueError("give either checkpoint(s) or weights.reward=[...], not both")
    env = check_config(cfg)
    models: dict[str, Any] = {}
    # readable, of this env and its task, before any work
    mismatches = check_checkpoint_tasks(paths, cfg.env, allow_mismatch=cfg.allow_env_mismatch)
    for path in paths:
        model = env.load(path)
        label = env.model_method(model)
        if label in models:
            raise ValueError(f"checkpoints: two checkpoints of method {label!r} ({path})")
        models[label] = model

    def body(
        env: ExperimentEnv, planner: Planner, out: Path, writer: Any, config: dict[str, Any]
    ) -> dict[str, Any]:
        del config
        todo = models or env.untrained_models(cfg.weights)
        summary = env.evaluate(
            todo, planner=planner, seed=cfg.seed, out_dir=out, writer=writer, progress=cfg.progress
        )
        extra = {"env_mismatch": mismatches} if mismatches else {}
        write_json(out / "evaluation.json", {"models": sorted(todo), **summary, **extra})
        return summary

    if not models and not env.trains_untrained_models:
        models = env.untrained_models(cfg.weights)  # e.g. wrong-length weights fail here
    return _run("evaluate", cfg, output_dir, body, metadata=metadata)
