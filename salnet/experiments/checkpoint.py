"""The one checkpoint format of salnet (``checkpoint.pt`` of ``train.py``, every env).

A checkpoint is a ``torch.save`` of plain data (loadable with ``weights_only=True``, so a
malicious pickle is refused):

* ``format``: ``"salnet.checkpoint/2"``; ``env``: the env plug-in that trained it;
* ``method``: the learner (``sal``, ``maxent``, ..., ``mce_irl``);
* ``reward`` / ``edge``: :func:`module_spec` of the reward and edge modules (``edge``: ``None``
  without a structure term), enough to rebuild them (:func:`module_from_spec`): linear
  rewards / edge weights, kernel rewards / edge weights (kernel name, parameters, support shape),
  :class:`~salnet.model.kernels.FeatureBlockReward` of those, and any other ``nn.Module`` as
  ``{"type": "module", "target": import path, "args": constructor arguments}`` (the arguments
  :func:`~salnet.learning.modules.build_module` used, or the module's ``hparams``; plain data);
* ``state_dict``: the :class:`~salnet.learning.LearnedModel` state dict;
* ``learning_start``: the (S,) ``mu0`` the model was learned under (``None`` when unknown), the
  start distribution a model-consistent planner optimises (:mod:`salnet.model.start`);
* ``extras``: what the env needs beyond the model (plain data, e.g. the grasp feature
  transform); ``summary``: :meth:`LearnedModel.summary`; ``config``: the run's config as a dict;
* ``robust``: ``planner=robust``'s choice for this model (``None`` otherwise): its
  :meth:`~salnet.planning.robust.RobustPlanner.record` (choice, validation table, noise model,
  seed, planner options) as plain data, the model's ``robust_record`` attribute. Loading sets
  the attribute back; ``evaluate.py`` plans with the stored choice when its planner options,
  noise model, horizon and discount are the configured ones, and otherwise re-fits with a
  warning naming the differences (:meth:`~salnet.planning.robust.RobustPlanner.for_model`).

Version 1 gridworld checkpoints (``salnet.checkpoint/1``) are read too.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any, cast

import torch
from torch import nn

from salnet.experiments.runs import atomic_path
from salnet.learning import LearnedModel
from salnet.learning.modules import build_module, module_args, module_target
from salnet.model.kernels import (
    AffineModel,
    FeatureBlockReward,
    KernelEdgeWeights,
    KernelReward,
    LinearEdgeWeights,
    LinearReward,
)

logger = logging.getLogger(__name__)

__all__ = [
    "FORMAT",
    "load_checkpoint",
    "module_from_spec",
    "module_spec",
    "read_checkpoint",
    "save_checkpoint",
]

FORMAT = "salnet.checkpoint/2"
_V1 = "salnet.checkpoint/1"
_LINEAR = {"linear_reward": LinearReward, "linear_edge": LinearEdgeWeights}
_KERNEL = {"kernel_reward": KernelReward, "kernel_edge": KernelEdgeWeights}


def module_spec(module: nn.Module) -> dict[str, Any]:
    """Plain-data description of a reward / edge module (no parameter values).

    Raises:
        ValueError: for a module whose class cannot be imported by path (defined in a function)
            or whose constructor arguments are unknown or not plain data.
    """
    kind = {
        LinearReward: "linear_reward",
        LinearEdgeWeights: "linear_edge",
        KernelReward: "kernel_reward",
        KernelEdgeWeights: "kernel_edge",
        FeatureBlockReward: "feature_block",
    }.get(type(module))
    if kind in _LINEAR:
        assert isinstance(module, LinearReward)  # kind is its exact type's
        mask, values = module.fixed_mask.cpu(), module.fixed_values.cpu()
        return {
            "type": kind,
            "num_features": int(module.weights.numel()),
            "fixed": {int(k): float(values[k]) for k in torch.nonzero(mask).flatten().tolist()},
        }
    if kind in _KERNEL:
        assert isinstance(module, KernelReward)
        return {
            "type": kind,
            "kernel": module.kernel_name,
            "params": {k: float(v) for k, v in module.kernel_params.items()},
            "support_shape": list(module.support.shape),
        }
    if kind == "feature_block":
        assert isinstance(module, FeatureBlockReward)
        return {
            "type": kind,
            "parts": [
                {"module": module_spec(p), "cols": list(c), "gate": g}
                for p, c, g in zip(module.parts, module.cols, module.gates, strict=False)
            ],
        }
    target, args = module_target(module), module_args(module)
    if "<locals>" in target:
        raise ValueError(
            f"save_checkpoint: {type(module).__name__} is defined inside a function ({target}); "
            "a checkpoint rebuilds modules by import path: define it at module level"
        )
    if args is None:
        raise ValueError(
            f"save_checkpoint: the constructor arguments of {target} are unknown; build it with "
            "salnet.learning.modules.build_module (a config's _target_) or give it an `hparams` "
            "dict of its constructor arguments"
        )
    try:
        args = json.loads(json.dumps(args))
    except (TypeError, ValueError):
        raise ValueError(
            f"save_checkpoint: the constructor arguments of {target} are not plain data: {args!r}"
        ) from None
    return {"type": "module", "target": target, "args": args}


def module_from_spec(spec: Mapping[str, Any]) -> nn.Module:
    """Rebuilds a module of :func:`module_spec` (parameters zero until a state dict is loaded).

    Raises:
        ValueError: for an unknown or malformed spec.
    """
    try:
        kind = spec["type"]
        if kind in _LINEAR:
            fixed = {int(i): float(v) for i, v in dict(spec.get("fixed") or {}).items()}
            return _LINEAR[kind](int(spec["num_features"]), fixed=fixed)
        if kind in _KERNEL:
            support = torch.zeros(*[int(n) for n in spec["support_shape"]], dtype=torch.float64)
            return _KERNEL[kind](support, spec["kernel"], dict(spec.get("params") or {}) or None)
        if kind == "feature_block":
            return FeatureBlockReward(
                [
                    (cast(AffineModel, module_from_spec(p["module"])), p["cols"], p["gate"])
                    for p in spec["parts"]  # module_spec writes linear / kernel parts only
                ]
            )
        if kind == "module":
            args = dict(spec.get("args") or {})
            return build_module("checkpoint module", {**args, "_target_": spec["target"]})
    except (KeyError, TypeError, AttributeError) as exc:
        raise ValueError(f"malformed module spec {spec!r} ({type(exc).__name__}: {exc})") from None
    raise ValueError(f"unknown module type {spec.get('type')!r}")


def save_checkpoint(
    path: str | Path,
    model: LearnedModel,
    *,
    env: str = "gridworld",
    extras: Mapping[str, Any] | None = None,
    config: Mapping[str, Any] | None = None,
) -> Path:
    """Writes ``model`` (trained on ``env``) with ``extras`` and the run's ``config`` to ``path``
    atomically (a temporary file renamed over ``path``); returns the path.

    Raises:
        ValueError: for modules the format does not support (:func:`module_spec`).
    """
    path = Path(path)
    start = getattr(model, "learning_start", None)
    payload = {
        "format": FORMAT,
        "env": env,
        "method": model.method,
        "reward": module_spec(model.reward),
        "edge": None if model.edge is None else module_spec(model.edge),
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "learning_start": None if start is None else start.detach().cpu(),
        "extras": dict(extras or {}),
        "summary": model.summary(),
        "config": dict(config or {}),
        "robust": _plain_record(getattr(model, "robust_record", None)),
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return path


def _plain_record(record: Any) -> Any:
    """A ``planner=robust`` record as plain data (``torch.load(weights_only=True)`` reads it).

    Raises:
        ValueError: for a record that is not JSON-like data.
    """
    if record is None:
        return None
    try:
        return json.loads(json.dumps(record))
    except (TypeError, ValueError):
        raise ValueError(f"save_checkpoint: robust_record is not plain data: {record!r}") from None


def _upgrade_v1(payload: dict[str, Any]) -> dict[str, Any]:
    k = payload["kernels"]
    if k.get("reward") != "linear" or k.get("edge") not in (None, "linear"):
        raise ValueError(f"unsupported kernels {k}")
    return {
        **payload,
        "format": FORMAT,
        "env": "gridworld",
        "extras": {},
        "reward": {
            "type": "linear_reward",
            "num_features": k["num_features"],
            "fixed": k.get("fixed", {}),
        },
        "edge": None
        if k["edge"] is None
        else {"type": "linear_edge", "num_features": k["num_edge_features"], "fixed": {}},
    }


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """The raw checkpoint dict, validated (version 1 upgraded).

    Raises:
        FileNotFoundError: if ``path`` does not exist (the message names it).
        ValueError: naming the file, for anything that is not a salnet checkpoint (a text file
            renamed ``.pt``, a truncated file, another format).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {str(path)!r}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises KeyError, IndexError, ... for junk
        raise ValueError(
            f"checkpoint {str(path)!r} could not be read ({type(exc).__name__}: {exc}); "
            "is it a checkpoint.pt written by train.py?"
        ) from None
    fmt = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
    if fmt not in (FORMAT, _V1):
        raise ValueError(
            f"checkpoint {str(path)!r} is not a {FORMAT} file (format {fmt!r}); "
            "is it a checkpoint.pt written by train.py?"
        )
    need = (
        ("method", "state_dict", "kernels")
        if fmt == _V1
        else ("env", "method", "reward", "edge", "state_dict")
    )
    missing = [k for k in need if k not in payload]
    if missing:
        raise ValueError(f"checkpoint {str(path)!r}: missing {missing}")
    if fmt == _V1:
        try:
            payload = _upgrade_v1(payload)
        except (KeyError, TypeError, AttributeError, ValueError) as exc:
            raise ValueError(f"checkpoint {str(path)!r}: {exc}") from None
    assert isinstance(payload, dict)  # anything else has no format and was refused above
    return payload


def load_checkpoint(path: str | Path, *, env: str | None = None, with_payload: bool = False) -> Any:
    """Rebuilds the :class:`LearnedModel` saved by :func:`save_checkpoint`.

    The fit statistics are not restored (``result`` is ``None``); they are in the payload's
    ``summary``.

    Args:
        path: the checkpoint.
        env: if given, the env the checkpoint must come from.
        with_payload: return ``(model, payload)`` (for the env's ``extras``).

    Raises:
        FileNotFoundError: for a missing file.
        ValueError: naming the file, for a corrupt file, an unknown format, another env or
            mismatching parameters.
    """
    payload = read_checkpoint(path)
    if env is not None and payload["env"] != env:
        raise ValueError(
            f"checkpoint {str(path)!r} was trained on env={payload['env']}, not "
            f"env={env}; evaluate it with env={payload['env']} and the env.* "
            "settings it was trained with (.hydra/config.yaml of its run folder)"
        )
    try:
        reward = module_from_spec(payload["reward"])
        edge = None if payload["edge"] is None else module_from_spec(payload["edge"])
    except ValueError as exc:
        raise ValueError(f"checkpoint {str(path)!r}: cannot rebuild its modules ({exc})") from None
    try:
        model = LearnedModel(reward, edge, payload["method"]).to(torch.float64)
        model.load_state_dict(payload["state_dict"])
    except (RuntimeError, ValueError) as exc:
        raise ValueError(f"checkpoint {str(path)!r}: parameters do not fit ({exc})") from None
    model.separable = (payload.get("summary") or {}).get("separable")
    start = payload.get("learning_start")
    if start is not None:
        if not isinstance(start, torch.Tensor) or start.dim() != 1:
            raise ValueError(f"checkpoint {str(path)!r}: learning_start is not an (S,) tensor")
        model.learning_start = start.to(torch.float64)
    robust = payload.get("robust")
    if robust is not None:
        if not isinstance(robust, dict) or "choice" not in robust:
            raise ValueError(f"checkpoint {str(path)!r}: robust is not a planner=robust record")
        setattr(model, "robust_record", robust)  # noqa: B010 - nn.Module's typed __setattr__
    return (model, payload) if with_payload else model
