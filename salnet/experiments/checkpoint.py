"""Saving and loading learned gridworld / grasp models (``checkpoint.pt`` of ``train.py``).

A checkpoint is a ``torch.save`` of a plain dict (loadable with ``weights_only=True``):

* ``format``: ``"salnet.checkpoint/1"``;
* ``method``: the learner (``sal``, ``maxent``, ..., ``mce_irl``);
* ``kernels``: ``{"reward": "linear", "num_features": K, "fixed": {index: value},
  "edge": "linear" | None, "num_edge_features": L}``, enough to rebuild the modules;
* ``state_dict``: the :class:`~salnet.learning.LearnedModel` state dict;
* ``summary``: :meth:`LearnedModel.summary`; ``config``: the run's configuration as a dict.

Only primal linear models (:class:`~salnet.model.kernels.LinearReward` /
:class:`~salnet.model.kernels.LinearEdgeWeights`) are supported, which is what the gridworld
experiment learns.
"""

from __future__ import annotations

import logging
import pickle
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from salnet.learning import LearnedModel
from salnet.model.kernels import LinearEdgeWeights, LinearReward

logger = logging.getLogger(__name__)

__all__ = ["FORMAT", "load_checkpoint", "read_checkpoint", "save_checkpoint"]

FORMAT = "salnet.checkpoint/1"


def _kernel_info(model: LearnedModel) -> dict[str, Any]:
    reward, edge = model.reward, model.edge
    if type(reward) is not LinearReward or (edge is not None and type(edge) is not LinearEdgeWeights):
        raise ValueError(
            f"save_checkpoint: only primal linear models are supported, got reward "
            f"{type(reward).__name__} and edge {type(edge).__name__}"
        )
    mask, values = reward.fixed_mask.cpu(), reward.fixed_values.cpu()
    return {
        "reward": "linear",
        "num_features": int(reward.weights.numel()),
        "fixed": {int(k): float(values[k]) for k in torch.nonzero(mask).flatten().tolist()},
        "edge": None if edge is None else "linear",
        "num_edge_features": 0 if edge is None else int(edge.weights.numel()),
    }


def save_checkpoint(
    path: str | Path, model: LearnedModel, *, config: Mapping[str, Any] | None = None
) -> Path:
    """Writes ``model`` (and the run's ``config``) to ``path``; returns the path."""
    path = Path(path)
    payload = {
        "format": FORMAT,
        "method": model.method,
        "kernels": _kernel_info(model),
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "summary": model.summary(),
        "config": dict(config or {}),
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(payload, path)
    return path


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """The raw checkpoint dict, validated.

    Raises:
        FileNotFoundError: if ``path`` does not exist (the message names it).
        ValueError: if the file is not a readable salnet checkpoint.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {str(path)!r}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, OSError, ValueError, TypeError) as exc:
        raise ValueError(
            f"checkpoint {str(path)!r} could not be read ({type(exc).__name__}: {exc}); "
            "is it a checkpoint.pt written by train.py?"
        ) from None
    missing = [k for k in ("format", "method", "kernels", "state_dict") if k not in payload] \
        if isinstance(payload, dict) else ["format"]
    if missing or payload.get("format") != FORMAT:
        raise ValueError(
            f"checkpoint {str(path)!r} is not a {FORMAT} file (missing {missing} or format "
            f"{payload.get('format') if isinstance(payload, dict) else type(payload).__name__!r})"
        )
    return payload


def load_checkpoint(path: str | Path) -> LearnedModel:
    """Rebuilds the :class:`LearnedModel` saved by :func:`save_checkpoint`.

    The fit statistics are not restored (``result`` is ``None``); they are in
    ``read_checkpoint(path)["summary"]``.

    Raises:
        FileNotFoundError: for a missing file.
        ValueError: for a corrupt file, an unknown format or mismatching parameters.
    """
    payload = read_checkpoint(path)
    k = payload["kernels"]
    if k.get("reward") != "linear" or k.get("edge") not in (None, "linear"):
        raise ValueError(f"checkpoint {str(path)!r}: unsupported kernels {k}")
    reward = LinearReward(int(k["num_features"]), fixed={int(i): v for i, v in k["fixed"].items()})
    edge = LinearEdgeWeights(int(k["num_edge_features"])) if k["edge"] == "linear" else None
    model = LearnedModel(reward, edge, payload["method"])
    try:
        model.load_state_dict(payload["state_dict"])
    except RuntimeError as exc:
        raise ValueError(f"checkpoint {str(path)!r}: parameters do not fit ({exc})") from None
    model.separable = payload.get("summary", {}).get("separable")
    return model
