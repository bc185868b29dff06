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
  otherwise the ``reset_parameters()`` of its submodules under a seeded, forked global RNG.
"""

from __future__ import annotations

import inspect
import logging
from collections.abc import Sequence

import torch
from torch import nn

from salnet.model.kernels import is_affine

logger = logging.getLogger(__name__)

__all__ = ["check_module", "module_output", "regularizer", "reinitialize"]


def check_module(name: str, module: object) -> nn.Module:
    """``module`` if it is an ``nn.Module`` with a ``forward`` (ValueError / TypeError otherwise)."""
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


def module_output(name: str, module: nn.Module, x: torch.Tensor, n: int) -> torch.Tensor:
    """``module(x)`` as a float64 ``(n,)`` vector (a trailing singleton ``(n, 1)`` is squeezed).

    Raises:
        ValueError: naming ``name``, for an output of another shape.
        TypeError: if ``forward`` does not return a tensor.
    """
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
        return own()
    params = [p for p in module.parameters() if p.requires_grad]
    if not params:
        return 0.0
    return sum(p.pow(2).sum() for p in params)


def _takes_generator(fn) -> bool:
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
