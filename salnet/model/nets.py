"""Neural reward (and edge) models for deep SAL: any ``nn.Module`` the learner trains exactly.

References:
    A. Boularias, O. Kroemer, J. Peters. Structured Apprenticeship Learning. ECML PKDD 2012
    (Eq. 5: the likelihood these modules are trained on by :func:`salnet.learning.learn`).
    M. Wulfmeier, P. Ondruska, I. Posner. Maximum Entropy Deep Inverse Reinforcement Learning.
    arXiv:1507.04888, 2015 (the fully-convolutional reward on grid-shaped feature maps).

The module contract of :func:`salnet.learning.learn`: a reward model maps state-action features
``(..., K)`` to rewards ``(...)``; an edge model maps edge features ``(..., K_e)`` to edge
weights ``(...)``. These modules are *not* affine in their parameters (they do not subclass
:class:`~salnet.model.kernels.AffineModel`), so the learner runs the autograd path with L-BFGS
over all their parameters; the likelihood is then non-concave and ``restarts`` (re-drawn by
:meth:`reset_parameters` from a seeded generator) keep the best fit.

Both modules are float64 (the likelihood's precision), draw their initial parameters from a
``torch.Generator`` seeded by ``seed`` (never the global RNG) and keep their constructor
arguments in ``hparams`` (plain data, what a checkpoint stores to rebuild them).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, ClassVar, cast

import torch
from torch import nn

__all__ = ["ACTIVATIONS", "BlockMLPReward", "FCNReward", "MLPReward"]

ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "softplus": nn.Softplus}


def _check_hidden(hidden: int | Sequence[int]) -> list[int]:
    sizes = [hidden] if isinstance(hidden, int) else list(hidden)
    if any(isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in sizes):
        raise ValueError(f"hidden: expected positive layer widths, got {hidden!r}")
    return sizes


def _check_activation(activation: str) -> str:
    if activation not in ACTIVATIONS:
        raise ValueError(f"activation: expected one of {sorted(ACTIVATIONS)}, got {activation!r}")
    return activation


def _uniform_(t: torch.Tensor, bound: float, generator: torch.Generator) -> None:
    """``t ~ U(-bound, bound)`` from ``generator`` (drawn on the CPU, then copied)."""
    draw = torch.rand(t.shape, generator=generator, dtype=torch.float64) * 2.0 - 1.0
    with torch.no_grad():
        t.copy_((bound * draw).to(t.device, t.dtype))


def _reset_layer(layer: nn.Linear | nn.Conv2d, generator: torch.Generator) -> None:
    """PyTorch's default ``Linear`` / ``Conv2d`` scale, ``U(-1/sqrt(fan_in), 1/sqrt(fan_in))``,
    drawn from ``generator``."""
    fan_in = layer.weight[0].numel()
    bound = 1.0 / math.sqrt(fan_in)
    _uniform_(layer.weight, bound, generator)
    if layer.bias is not None:
        _uniform_(layer.bias, bound, generator)


class MLPReward(nn.Module):
    """A multilayer perceptron ``(..., K) -> (...)``: ``R(s, a) = f_theta(phi(s, a))``.

    ``hidden`` layers with ``activation`` between them, then a linear output unit. Used as a
    reward model it gives deep SAL (``method="sal"``) or deep MaxEnt IRL (``method="mce_irl"``);
    on edge features it is an edge model.

    Args:
        in_features: K (``num_features`` of the MDP; ``num_edge_features`` for an edge model).
        hidden: width of each hidden layer (an int for one layer; ``()`` is a linear model
            trained by autograd).
        activation: one of :data:`ACTIVATIONS`.
        seed: seeds the initial parameters (:meth:`reset_parameters`).

    Raises:
        ValueError: for a bad ``in_features``, ``hidden`` or ``activation``.

    Row-wise (``rowwise = True``): a row's value depends on that row alone, so the learners
    evaluate it once per distinct feature row (:func:`salnet.learning.modules.module_output`).

    Example:
        >>> import torch
        >>> net = MLPReward(3, hidden=8, seed=0)
        >>> net(torch.zeros(5, 3, dtype=torch.float64)).shape
        torch.Size([5])
    """

    rowwise: ClassVar[bool] = True

    def __init__(
        self,
        in_features: int,
        hidden: int | Sequence[int] = (32,),
        activation: str = "tanh",
        seed: int = 0,
    ) -> None:
        super().__init__()
        if isinstance(in_features, bool) or not isinstance(in_features, int) or in_features < 1:
            raise ValueError(f"in_features: expected a positive integer, got {in_features!r}")
        sizes = _check_hidden(hidden)
        act = ACTIVATIONS[_check_activation(activation)]
        self.hparams: dict[str, Any] = {
            "in_features": in_features,
            "hidden": sizes,
            "activation": activation,
            "seed": int(seed),
        }
        layers: list[nn.Module] = []
        width = in_features
        with torch.random.fork_rng(devices=[]):  # nn.Linear's own init draws globally
            for h in sizes:
                layers += [nn.Linear(width, h, dtype=torch.float64), act()]
                width = h
            layers.append(nn.Linear(width, 1, dtype=torch.float64))
        self.net = nn.Sequential(*layers)
        self.in_features = in_features
        self.reset_parameters(torch.Generator().manual_seed(int(seed)))

    def reset_parameters(self, generator: torch.Generator | None = None) -> None:
        """Re-draws every layer from ``generator`` (default: seeded by ``hparams["seed"]``)."""
        gen = generator or torch.Generator().manual_seed(self.hparams["seed"])
        for layer in self.net:
            if isinstance(layer, nn.Linear):
                _reset_layer(layer, gen)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(..., K) -> (...)``.

        Raises:
            ValueError: if the last dimension of ``x`` is not K.
        """
        if x.dim() < 1 or x.shape[-1] != self.in_features:
            raise ValueError(
                f"features: expected shape (..., {self.in_features}), got {tuple(x.shape)}"
            )
        first = cast(nn.Linear, self.net[0])  # nn.Sequential indexes as a Module
        return self.net(x.to(first.weight.dtype))[..., 0]


class BlockMLPReward(nn.Module):
    """One :class:`MLPReward` per block of feature columns, each switched on by an indicator
    column: ``R(x) = sum_j x[g_j] * f_j(x[cols_j])``.

    The nonlinear counterpart of :class:`~salnet.model.kernels.FeatureBlockReward` (same
    ``(cols, gate)`` layout): a layered MDP gives each stage its own network, e.g. the grasp
    MDP's eigenvalue features at t = 1 and its collision bits at t = 2. Row-wise, as
    :class:`MLPReward`.

    Args:
        blocks: ``(cols, gate)`` pairs: the feature columns of block ``j`` and the index of its
            0/1 gate column (``None``: always on).
        hidden: hidden widths of every block's MLP (:class:`MLPReward`).
        activation: one of :data:`ACTIVATIONS`.
        seed: block ``j``'s MLP is seeded with ``seed + j``.

    Raises:
        ValueError: for no blocks, an empty or negative column list or gate, or bad ``hidden`` /
            ``activation``.

    Example:
        >>> import torch
        >>> net = BlockMLPReward([([1, 2], 0), ([4], 3)], hidden=4)
        >>> x = torch.tensor([[1.0, 0.5, -0.5, 0.0, 2.0]], dtype=torch.float64)
        >>> bool(net(x) == net.mlps[0](x[:, [1, 2]]))  # only the first block's gate is on
        True
    """

    rowwise: ClassVar[bool] = True

    def __init__(
        self,
        blocks: Sequence[tuple[Sequence[int], int | None]],
        hidden: int | Sequence[int] = (16,),
        activation: str = "tanh",
        seed: int = 0,
    ) -> None:
        super().__init__()
        if not blocks:
            raise ValueError("blocks: expected at least one (cols, gate) pair")
        cols_list: list[list[int]] = []
        gates: list[int | None] = []
        for j, block in enumerate(blocks):
            try:
                cols, gate = block
                cols = [int(c) for c in cols]
            except (TypeError, ValueError):
                raise ValueError(
                    f"blocks[{j}]: expected a (cols, gate) pair, got {block!r}"
                ) from None
            if not cols or min(cols) < 0 or (gate is not None and int(gate) < 0):
                raise ValueError(
                    f"blocks[{j}]: expected non-empty non-negative columns and gate, got {block!r}"
                )
            cols_list.append(cols)
            gates.append(None if gate is None else int(gate))
        sizes = _check_hidden(hidden)
        self.hparams: dict[str, Any] = {
            "blocks": [[c, g] for c, g in zip(cols_list, gates, strict=True)],
            "hidden": sizes,
            "activation": _check_activation(activation),
            "seed": int(seed),
        }
        self.cols, self.gates = cols_list, gates
        self.mlps = nn.ModuleList(
            MLPReward(len(c), sizes, activation, int(seed) + j) for j, c in enumerate(cols_list)
        )
        # the columns forward reads: every block's columns and gate
        self.in_features = 1 + max(
            [*(max(c) for c in cols_list), *(g for g in gates if g is not None)]
        )

    def reset_parameters(self, generator: torch.Generator | None = None) -> None:
        """Re-draws every block's MLP from ``generator`` (default: each from its own seed)."""
        for mlp in self.mlps:
            cast(MLPReward, mlp).reset_parameters(generator)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(N, K) -> (N,)``.

        Raises:
            ValueError: if ``x`` has fewer than the columns the blocks read.
        """
        if x.dim() != 2 or x.shape[1] < self.in_features:
            raise ValueError(
                f"features: expected shape (N, >= {self.in_features}), got {tuple(x.shape)}"
            )
        x = x.to(torch.float64)
        out: torch.Tensor | None = None
        for mlp, cols, gate in zip(self.mlps, self.cols, self.gates, strict=True):
            r = mlp(x[:, cols])
            r = r if gate is None else x[:, gate] * r
            out = r if out is None else out + r
        assert out is not None  # at least one block (checked in __init__)
        return out


class FCNReward(nn.Module):
    """A fully-convolutional reward for grid-shaped feature maps (Wulfmeier et al.'s FCN).

    The MDP's states are the cells of a grid ``width`` cells wide, state ``s = row * width +
    col``, each with the same ``num_actions`` actions, so its pairs are ordered
    ``p = s * num_actions + a`` (every action valid, as in the gridworld). The features
    ``(..., P, K)`` are read as a map of ``P / (width A)`` rows with ``A K`` channels per cell,
    passed through ``kernel_size x kernel_size`` same-padded convolutions with ``activation``,
    and a ``1 x 1`` convolution gives ``A`` channels, one reward per action: ``R (..., P)``. The
    parameters do not depend on the grid's height (inferred from ``P`` unless ``height`` is
    given), so a model learned on one map rewards any map of the same width.

    Args:
        in_features: K.
        width: cells per grid row.
        num_actions: A.
        height: rows, enforced when given; ``None`` infers them from ``P``.
        hidden: channels of each hidden convolution.
        kernel_size: odd size of the hidden convolutions.
        activation: one of :data:`ACTIVATIONS`.
        seed: seeds the initial parameters.

    Raises:
        ValueError: for bad sizes, an even ``kernel_size`` or an unknown ``activation``.
    """

    def __init__(
        self,
        in_features: int,
        width: int,
        num_actions: int,
        *,
        height: int | None = None,
        hidden: int | Sequence[int] = (16,),
        kernel_size: int = 3,
        activation: str = "relu",
        seed: int = 0,
    ) -> None:
        super().__init__()
        for name, v in (
            ("in_features", in_features),
            ("width", width),
            ("num_actions", num_actions),
            ("height", 1 if height is None else height),
        ):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name}: expected a positive integer, got {v!r}")
        if not isinstance(kernel_size, int) or kernel_size < 1 or kernel_size % 2 == 0:
            raise ValueError(f"kernel_size: expected an odd positive integer, got {kernel_size!r}")
        sizes = _check_hidden(hidden)
        act = ACTIVATIONS[_check_activation(activation)]
        self.hparams: dict[str, Any] = {
            "in_features": in_features,
            "width": width,
            "num_actions": num_actions,
            "height": height,
            "hidden": sizes,
            "kernel_size": kernel_size,
            "activation": activation,
            "seed": int(seed),
        }
        self.in_features, self.height, self.width = in_features, height, width
        self.num_actions = num_actions
        layers: list[nn.Module] = []
        ch = num_actions * in_features
        with torch.random.fork_rng(devices=[]):  # nn.Conv2d's own init draws globally
            for h in sizes:
                layers += [
                    nn.Conv2d(ch, h, kernel_size, padding=kernel_size // 2, dtype=torch.float64),
                    act(),
                ]
                ch = h
            layers.append(nn.Conv2d(ch, num_actions, 1, dtype=torch.float64))
        self.net = nn.Sequential(*layers)
        self.reset_parameters(torch.Generator().manual_seed(int(seed)))

    def reset_parameters(self, generator: torch.Generator | None = None) -> None:
        """Re-draws every convolution from ``generator`` (default: seeded by ``hparams``)."""
        gen = generator or torch.Generator().manual_seed(self.hparams["seed"])
        for layer in self.net:
            if isinstance(layer, nn.Conv2d):
                _reset_layer(layer, gen)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(..., H W A, K) -> (..., H W A)``.

        Raises:
            ValueError: if ``x`` is not ``(..., H W A, K)`` for this width and A (and height).
        """
        W, A, K = self.width, self.num_actions, self.in_features
        P = x.shape[-2] if x.dim() >= 2 else -1
        H = self.height if self.height is not None else (P // (W * A) if P > 0 else 0)
        if x.dim() < 2 or H < 1 or x.shape[-2:] != (H * W * A, K):
            rows = "H" if self.height is None else str(self.height)
            raise ValueError(
                f"features: expected shape (..., {rows} * {W * A}, {K}) (a grid {W} cells wide, "
                f"{A} actions per cell, pairs ordered state * {A} + action), got {tuple(x.shape)}"
            )
        lead = x.shape[:-2]
        first = cast(nn.Conv2d, self.net[0])  # nn.Sequential indexes as a Module
        maps = x.to(first.weight.dtype).reshape(-1, H, W, A * K).permute(0, 3, 1, 2)
        out = self.net(maps)  # (N, A, H, W)
        return out.permute(0, 2, 3, 1).reshape(*lead, H * W * A)
