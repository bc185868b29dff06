"""The module contract of the learners: any ``nn.Module`` as reward or edge model (Eq. 5).

A reward model maps state-action features ``(..., K)`` to rewards ``(...)``; an edge model maps
edge features ``(..., K_e)`` to edge weights ``(...)``. What the learners need beyond ``forward``
is declared, never guessed from attribute names:

* affinity: subclasses of :class:`~salnet.model.kernels.AffineModel` (the shipped linear and
  kernel models) are affine in their parameters and take the fixed-design fast path; every other
  module takes the autograd path over **all** its parameters;
* the prior: ``l2 / 2`` times ``module.regularizer()`` where the module defines it, otherwise
  times the squared norm of all its trainable parameters;
* restarts: ``module.reset_parameters(generator=...)`` where the module accepts a generator,
  otherwise the ``reset_parameters()`` of its submodules under a seeded, forked global RNG;
* row-wise: a module with the attribute ``rowwise = True`` (the shipped
  :class:`~salnet.model.nets.MLPReward` and :class:`~salnet.model.nets.BlockMLPReward`)
  declares that the value of a feature row depends on that row alone. It is then evaluated
  once per *distinct* feature row and gathered (:func:`feature_rows`, :func:`module_output`):
  the same function, exactly, at the cost of the distinct rows (the gridworld has 3). The
  learners compute the distinct rows once per ``learn``; ``reward_of`` takes the same path, so
  it stays bit-equal to the reward the optimiser saw.
"""

from __future__ import annotations

import importlib
import inspect
import json
import logging
import weakref
from collections.abc import Mapping, Sequence
from typing import Any, cast

import torch
from torch import nn

from salnet.model.kernels import is_affine

logger = logging.getLogger(__name__)

__all__ = [
    "build_module",
    "check_module",
    "feature_rows",
    "import_target",
    "is_rowwise",
    "learner_modules",
    "module_args",
    "module_output",
    "module_target",
    "regularizer",
    "reinitialize",
    "row_values",
]


def check_module(name: str, module: object) -> nn.Module:
    """``module`` if it is an ``nn.Module`` with a ``forward`` (ValueError / TypeError
    otherwise)."""
    if not isinstance(module, nn.Module):
        raise TypeError(
            f"{name}: expected a torch.nn.Module mapping features (..., K) to values (...), got "
            f"{type(module).__name__}"
        )
    if not is_affine(module) and type(module).forward is nn.Module.forward:
        raise ValueError(
            f"{name}: {type(module).__name__} has no forward(); a reward / edge model maps "
            "features (..., K) to values (...) (subclass salnet.model.kernels.AffineModel for "
            "the fixed-design fast path)"
        )
    return module


def is_rowwise(module: object) -> bool:
    """Whether ``module`` declares itself row-wise (``module.rowwise is True``: the value of a
    feature row depends on that row alone). Declared, never guessed."""
    return getattr(module, "rowwise", False) is True


#: the distinct rows of a feature matrix and, per row, the index of its distinct row
FeatureRows = tuple[torch.Tensor, torch.Tensor]


def feature_rows(module: object, x: torch.Tensor) -> FeatureRows | None:
    """``(unique rows (U, K), inverse (N,))`` of the features ``x`` (N, K) when ``module`` is
    row-wise (:func:`is_rowwise`), else ``None``: ``x == unique[inverse]``, the rows sorted
    (``torch.unique(x, dim=0, return_inverse=True)``, deterministic)."""
    if not is_rowwise(module) or x.dim() != 2:
        return None
    unique, inverse = torch.unique(x, dim=0, return_inverse=True)
    return unique, inverse


def module_output(
    name: str,
    module: nn.Module,
    x: torch.Tensor,
    n: int,
    *,
    rows: FeatureRows | None = None,
) -> torch.Tensor:
    """``module(x)`` as a float64 ``(n,)`` vector (a trailing singleton ``(n, 1)`` is squeezed).

    A row-wise module (:func:`is_rowwise`) is evaluated on the distinct rows of ``x`` only and
    gathered, ``module(unique)[inverse]``: the same values (a row-wise module gives a row the
    same value whatever else is in the batch), at the cost of the distinct rows. ``rows`` is
    :func:`feature_rows` of ``x`` computed beforehand (the learners: once per ``learn``);
    ``None`` computes it here.

    Raises:
        ValueError: naming ``name``, for an output of another shape.
        TypeError: if ``forward`` does not return a tensor.
    """
    if rows is None:
        rows = feature_rows(module, x)
    if rows is not None:
        unique, inverse = rows
        return _output(name, module, unique, len(unique))[inverse]
    return _output(name, module, x, n)


def row_values(name: str, module: nn.Module, rows: FeatureRows) -> torch.Tensor:
    """``module`` on the distinct rows of :func:`feature_rows` only, (U,) float64: what
    :func:`module_output` gathers (the same bits)."""
    unique, _ = rows
    return _output(name, module, unique, len(unique))


def _output(name: str, module: nn.Module, x: torch.Tensor, n: int) -> torch.Tensor:
    out = module(x)
    if not isinstance(out, torch.Tensor):
        raise TypeError(f"{name}: forward returned {type(out).__name__}, expected a tensor")
    if out.dim() == 2 and out.shape[1] == 1:
        out = out[:, 0]
    if out.shape != (n,):
        raise ValueError(
            f"{name}: {type(module).__name__} maps features {tuple(x.shape)} to shape "
            f"{tuple(out.shape)}, expected ({n},) (one value per row)"
        )
    return out.to(torch.float64)


def regularizer(module: nn.Module) -> torch.Tensor | float:
    """The prior term scaled by ``l2 / 2``: ``module.regularizer()`` if the module defines one,
    else ``sum ||p||^2`` over its trainable parameters."""
    own = getattr(module, "regularizer", None)
    if callable(own):
        return cast("torch.Tensor | float", own())
    params = [p for p in module.parameters() if p.requires_grad]
    if not params:
        return 0.0
    return sum(p.pow(2).sum() for p in params)


def _takes_generator(fn: Any) -> bool:
    try:
        return "generator" in inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False


def reinitialize(name: str, module: nn.Module, seed: int) -> None:
    """Re-draws ``module``'s parameters, seeded by ``seed`` (a restart of the learner).

    ``module.reset_parameters(generator=g)`` when it takes a generator (the shipped nets);
    otherwise ``reset_parameters()`` of every submodule that has one (``nn.Linear``,
    ``nn.Conv2d``, ...) under ``torch.random.fork_rng`` seeded with ``seed``, so the global RNG
    is left as it was.

    Raises:
        ValueError: naming ``name``, if nothing in the module can be re-drawn.
    """
    own = getattr(module, "reset_parameters", None)
    if callable(own) and _takes_generator(own):
        own(generator=torch.Generator().manual_seed(int(seed)))
        return
    devices = sorted({p.device.index or 0 for p in module.parameters() if p.device.type == "cuda"})
    found = False
    with torch.random.fork_rng(devices=devices):
        torch.manual_seed(int(seed))
        for m in module.modules():
            fn = getattr(m, "reset_parameters", None)
            if callable(fn):
                fn()
                found = True
    if not found:
        raise ValueError(
            f"restarts: {name} ({type(module).__name__}) has no reset_parameters(); give it "
            "reset_parameters(generator=None) or use restarts=1"
        )


def trainable(modules: Sequence[nn.Module | None]) -> list[nn.Parameter]:
    """The trainable parameters of ``modules`` (``None`` skipped), each once."""
    seen, out = set(), []
    for m in modules:
        if m is None:
            continue
        for p in m.parameters():
            if p.requires_grad and id(p) not in seen:
                seen.add(id(p))
                out.append(p)
    return out


# ---------------------------------------------------------------------------- built from config
#: constructor arguments of the modules :func:`build_module` made (what a checkpoint stores)
_BUILT_ARGS: weakref.WeakKeyDictionary[nn.Module, dict[str, Any]] = weakref.WeakKeyDictionary()


def import_target(name: str, target: Any) -> Any:
    """The class or function at the import path ``target`` (``"pkg.module.Name"``).

    Raises:
        ValueError: naming ``name``, if ``target`` is not a dotted path or cannot be imported.
    """
    if not isinstance(target, str) or "." not in target:
        raise ValueError(
            f"{name}._target_: expected an import path such as 'salnet.model.nets.MLPReward', "
            f"got {target!r}"
        )
    module_name, _, attr = target.rpartition(".")
    try:
        obj = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as exc:
        raise ValueError(
            f"{name}._target_: cannot import {target!r} ({type(exc).__name__}: {exc})"
        ) from None
    if not callable(obj):
        raise ValueError(f"{name}._target_: {target!r} is not callable")  # noqa: TRY004 (a config value)
    return obj


def _plain(name: str, value: Any) -> Any:
    """``value`` as JSON-like plain data (what ``torch.load(weights_only=True)`` accepts)."""
    try:
        return json.loads(json.dumps(value))
    except (TypeError, ValueError):
        raise ValueError(
            f"{name}: constructor arguments must be plain data (numbers, strings, lists, dicts), "
            f"got {value!r}"
        ) from None


def build_module(name: str, spec: Mapping[str, Any], **context: Any) -> nn.Module:
    """Builds the module of a config entry ``{"_target_": "pkg.Class", **args}``.

    Each ``context`` value (e.g. ``in_features=K``, ``width=W``, ``num_actions=A``, given by the
    env) is passed as well when the target's signature has a parameter of that name and
    ``spec`` does not set it. The arguments used are remembered, so
    :func:`salnet.experiments.checkpoint.save_checkpoint` can store them.

    Args:
        name: the config key, for messages (e.g. ``"method.reward_model"``).
        spec: ``_target_`` and keyword arguments (plain data).
        **context: values the env offers the constructor.

    Returns:
        The module.

    Raises:
        ValueError: naming ``name``, for an unimportable target, arguments it does not take, or
            something that is not an ``nn.Module``.
    """
    spec = dict(spec)
    target = spec.pop("_target_", None)
    cls = import_target(name, target)
    args = _plain(name, spec)
    try:
        params = inspect.signature(cls).parameters
        for key, value in context.items():
            if key in params and key not in args:
                args[key] = value
    except (TypeError, ValueError):
        pass
    try:
        module = cls(**args)
    except TypeError as exc:
        raise ValueError(f"{name}: {target}({args}) failed: {exc}") from None
    if not isinstance(module, nn.Module):
        raise ValueError(  # noqa: TRY004 (a config value)
            f"{name}: {target} made a {type(module).__name__}, not a torch.nn.Module"
        )
    _BUILT_ARGS[module] = args
    return module


def module_target(module: nn.Module) -> str:
    """The import path of ``module``'s class."""
    cls = type(module)
    return f"{cls.__module__}.{cls.__qualname__}"


def module_args(module: nn.Module) -> dict[str, Any] | None:
    """The constructor arguments of ``module``: those :func:`build_module` used, else the
    module's own ``hparams`` dict (the shipped nets keep one), else ``None``."""
    if module in _BUILT_ARGS:
        return dict(_BUILT_ARGS[module])
    own = getattr(module, "hparams", None)
    return dict(own) if isinstance(own, Mapping) else None


def learner_modules(
    reward_model: nn.Module | Mapping[str, Any] | None,
    edge_model: nn.Module | Mapping[str, Any] | None,
    restarts: int,
    *,
    reward_context: Mapping[str, Any],
    edge_context: Mapping[str, Any],
) -> dict[str, Any]:
    """``learn`` keywords for modules given as ``nn.Module`` s or config entries
    (``{"_target_": path, **args}``, built with the context offered to the constructor; an
    entry with ``_target_: null`` or ``None`` is left out: the learner's own model).

    Every env plug-in that takes config modules builds them here (the gridworld, the grasp
    task, through :func:`salnet.experiments.modules.method_modules` the others), once its
    training MDP exists; the entries are plain mappings, never a Hydra config.

    Returns:
        ``{"restarts": k, "reward_model": module, "edge_model": module}`` with only the given
        modules.
    """
    out: dict[str, Any] = {"restarts": int(restarts)}
    for key, spec, context in (
        ("reward_model", reward_model, reward_context),
        ("edge_model", edge_model, edge_context),
    ):
        if isinstance(spec, nn.Module):
            out[key] = spec
        elif spec is not None and spec.get("_target_") is not None:
            out[key] = build_module(f"method.{key}", dict(spec), **dict(context))
    return out
