"""Reward and edge kernels of Structured Apprenticeship Learning (paper Eq. 5).

By the representer theorem (paper section 3.5) the reward and the structure reward are

    R_alpha(s, a)   = sum_{s' in S^E} alpha_{s'} k(<s, a>, <s', pi^E(s')>)
    w_beta(e)       = sum_{e' in E^E, pi^E agrees on e'} beta_{e'} k_e(<e>, <e'>)
    R_beta(E, pi)   = sum_{e in E, pi agrees on e} w_beta(e)

with ``k`` a kernel on state-action feature vectors ``phi(s, a)`` and ``k_e`` a kernel on edge
feature vectors ``psi(e)``. Each model here is a ``torch.nn.Module`` whose learnable parameters
are the representer weights (``alpha`` or ``beta``); kernel hyperparameters are fixed. All models
are linear in their parameters, ``forward(x) = design_matrix(x) @ coefficients()``, and declare it
by subclassing :class:`AffineModel`: that declaration (never the presence of attributes such as
``design_matrix``) is what lets the learner precompute the design matrix once (the fixed-design
fast path of :func:`salnet.learning.learn`). Any other ``nn.Module`` is trained through autograd
over all its parameters.

Kernels (``x`` of shape (N, K), ``y`` of shape (M, K), result (N, M)):

* ``linear``:    ``k(x, y) = x . y`` (the paper's choice; primal weights ``theta = Y^T alpha``)
* ``quadratic``: ``k(x, y) = (x . y + c)^2``
* ``hamming``:   ``k(x, y) = sum_k [x_k == y_k]`` = K - Hamming distance, for binary features.
  The paper uses "the Hamming distance as a kernel"; a distance is not positive definite, the
  number of agreeing coordinates is (a sum of indicator kernels), so that is what we use.
* ``rbf``:       ``k(x, y) = exp(-||x - y||^2 / (2 sigma^2))``
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import cast

import torch
from torch import nn

__all__ = [
    "KERNELS",
    "AffineModel",
    "FeatureBlockReward",
    "KernelEdgeWeights",
    "KernelReward",
    "LinearEdgeWeights",
    "LinearReward",
    "hamming_kernel",
    "is_affine",
    "linear_kernel",
    "quadratic_kernel",
    "rbf_kernel",
    "unique_rows",
]


def _check_pair(x: torch.Tensor, y: torch.Tensor) -> None:
    if x.dim() != 2 or y.dim() != 2 or x.shape[1] != y.shape[1]:
        raise ValueError(
            f"kernel: expected x (N, K) and y (M, K) with the same K, got {tuple(x.shape)} and "
            f"{tuple(y.shape)}"
        )


def linear_kernel(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """``k(x, y) = x . y``; x (N, K), y (M, K) -> (N, M)."""
    _check_pair(x, y)
    return x @ y.T


def quadratic_kernel(x: torch.Tensor, y: torch.Tensor, c: float = 1.0) -> torch.Tensor:
    """``k(x, y) = (x . y + c)^2``; x (N, K), y (M, K) -> (N, M)."""
    _check_pair(x, y)
    return (x @ y.T + c) ** 2


def hamming_kernel(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """``k(x, y) = sum_k [x_k == y_k]`` (K minus the Hamming distance) for binary x, y."""
    _check_pair(x, y)
    for name, v in (("x", x), ("y", y)):
        if not bool(((v == 0) | (v == 1)).all()):
            raise ValueError(
                f"hamming_kernel: {name} must be binary (0/1), got values such as "
                f"{float(v[(v != 0) & (v != 1)][0])}"
            )
    # For 0/1 entries [x == y] = x y + (1 - x)(1 - y): a sum of two linear kernels.
    return x @ y.T + (1 - x) @ (1 - y).T


def rbf_kernel(x: torch.Tensor, y: torch.Tensor, sigma: float = 1.0) -> torch.Tensor:
    """``k(x, y) = exp(-||x - y||^2 / (2 sigma^2))``; x (N, K), y (M, K) -> (N, M)."""
    _check_pair(x, y)
    if sigma <= 0:
        raise ValueError(f"rbf_kernel: sigma must be positive, got {sigma}")
    return torch.exp(-torch.cdist(x, y).pow(2) / (2 * sigma**2))


KERNELS: Mapping[str, Callable[..., torch.Tensor]] = {
    "linear": linear_kernel,
    "quadratic": quadratic_kernel,
    "hamming": hamming_kernel,
    "rbf": rbf_kernel,
}


def unique_rows(x: torch.Tensor) -> torch.Tensor:
    """Distinct rows of ``x`` (M, K), in sorted order.

    Representer terms with identical feature vectors have identical kernel columns, so merging
    them (adding their weights) spans the same functions with the same RKHS norm: an exact
    reparametrisation that keeps L-BFGS well conditioned.
    """
    return torch.unique(x, dim=0)


def _kernel_fn(
    name: str, params: Mapping[str, float] | None
) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    if name not in KERNELS:
        raise ValueError(f"kernel: unknown kernel {name!r}; expected one of {sorted(KERNELS)}")
    fn, kw = KERNELS[name], dict(params or {})
    return lambda x, y: fn(x, y, **kw)


class AffineModel(nn.Module):
    """Base class of models *declared* affine in their parameters (the fixed-design fast path).

    A subclass promises ``forward(x) = design_matrix(x) @ coefficients()`` with a
    ``design_matrix`` that does not depend on the parameters and ``coefficients()`` affine in
    them, and a prior ``squared_norm()`` quadratic in them (the RKHS norm of Eq. 5's prior).
    :func:`salnet.learning.learn` then computes the design once and optimises the closed-form
    objective; it still verifies the promise (the design must carry no gradient and the
    coefficients / prior are probed at a seeded random point) and refuses a model that breaks it.
    Modules that are not subclasses take the autograd path, whatever attributes they have.
    """

    #: the declaration the learner reads (a class attribute, not guessed from other attributes)
    affine_in_parameters: bool = True
    weights: nn.Parameter

    def design_matrix(self, x: torch.Tensor) -> torch.Tensor:  # pragma: no cover - abstract
        """``(N, K) -> (N, D)``, independent of the parameters."""
        raise NotImplementedError

    def coefficients(self) -> torch.Tensor:
        """The vector ``c`` (D,) of ``forward(x) = design_matrix(x) @ c``, affine in the
        parameters (default: ``weights``)."""
        return self.weights

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Evaluates the model on feature rows ``x`` (N, K) -> (N,)."""
        return self.design_matrix(x) @ self.coefficients()

    def squared_norm(self) -> torch.Tensor:
        """Squared RKHS norm of the function (``||theta||^2`` for the primal linear model)."""
        raise NotImplementedError  # pragma: no cover

    def regularizer(self) -> torch.Tensor:
        """The prior term the learner scales by ``l2 / 2``: the squared RKHS norm."""
        return self.squared_norm()

    def prior_blocks(self) -> list[tuple[nn.Parameter, torch.Tensor]] | None:
        """``(weights, H)`` pairs with ``regularizer() = sum w^T H w`` (no linear or constant
        term in the trainable weights) in closed form, for the learner's fixed design; ``None``
        (the default, and for any subclass that overrides the prior) when unknown, and the
        learner probes the prior instead."""
        return None

    def _own_prior(self, owner: type) -> bool:
        """Whether this model's prior is ``owner``'s shipped ``squared_norm`` (not overridden)."""
        cls = type(self)
        return bool(
            cls.regularizer is AffineModel.regularizer
            and cls.squared_norm is vars(owner)["squared_norm"]
        )


def is_affine(module: nn.Module) -> bool:
    """Whether ``module`` declares itself affine in its parameters (:class:`AffineModel`)."""
    return isinstance(module, AffineModel) and type(module).affine_in_parameters is True


class LinearReward(AffineModel):
    """Primal linear reward ``R(s, a) = theta . phi(s, a)`` (paper section 2.1).

    Args:
        num_features: K.
        init: initial theta (K,), default zeros.
        fixed: ``{index: value}`` coordinates of theta held fixed (e.g. ``{0: 1.0}`` pins the goal
            weight, a normalisation); they are excluded from the prior.
    """

    # buffers (register_buffer), typed here for nn.Module's untyped attribute lookup
    fixed_mask: torch.Tensor
    fixed_values: torch.Tensor

    def __init__(
        self,
        num_features: int,
        init: torch.Tensor | None = None,
        fixed: Mapping[int, float] | None = None,
        dtype: torch.dtype = torch.float64,
    ) -> None:
        super().__init__()
        w = (
            torch.zeros(num_features, dtype=dtype)
            if init is None
            else torch.as_tensor(init, dtype=dtype).clone()
        )
        if w.shape != (num_features,):
            raise ValueError(f"init: expected shape ({num_features},), got {tuple(w.shape)}")
        self.weights = nn.Parameter(w)
        mask = torch.zeros(num_features, dtype=torch.bool)
        values = torch.zeros(num_features, dtype=dtype)
        for k, v in (fixed or {}).items():
            if not 0 <= int(k) < num_features:
                raise ValueError(f"fixed: index {k} outside [0, {num_features})")
            mask[int(k)], values[int(k)] = True, float(v)
        self.register_buffer("fixed_mask", mask)
        self.register_buffer("fixed_values", values)

    @property
    def theta(self) -> torch.Tensor:
        """Primal weights theta (K,), fixed coordinates included."""
        return torch.where(self.fixed_mask, self.fixed_values, self.weights)

    def design_matrix(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() != 2 or x.shape[1] != self.weights.shape[0]:
            raise ValueError(
                f"features: expected shape (N, {self.weights.shape[0]}), got {tuple(x.shape)}"
            )
        return x

    def coefficients(self) -> torch.Tensor:
        return self.theta

    def squared_norm(self) -> torch.Tensor:
        return (self.weights * ~self.fixed_mask).pow(2).sum()

    def prior_blocks(self) -> list[tuple[nn.Parameter, torch.Tensor]] | None:
        # ||w * ~fixed||^2: H = diag(~fixed)
        if not self._own_prior(LinearReward):
            return None
        return [(self.weights, torch.diag((~self.fixed_mask).to(torch.float64)))]


class KernelReward(AffineModel):
    """Representer reward ``R_alpha(s, a) = sum_j alpha_j k(phi(s, a), phi_j)`` (paper Eq. 5).

    Args:
        support: (M, K) feature vectors ``phi(s', pi^E(s'))`` of the expert's state-action pairs
            (pass them through :func:`unique_rows` to merge duplicates).
        kernel: one of :data:`KERNELS`.
        kernel_params: keyword arguments of the kernel (``c`` for quadratic, ``sigma`` for rbf).
    """

    support: torch.Tensor  # a buffer (register_buffer)

    def __init__(
        self,
        support: torch.Tensor,
        kernel: str = "linear",
        kernel_params: Mapping[str, float] | None = None,
    ) -> None:
        super().__init__()
        support = torch.as_tensor(support)
        if support.dim() != 2 or support.shape[0] == 0:
            raise ValueError(
                f"support: expected a non-empty (M, K) array, got {tuple(support.shape)}"
            )
        self.kernel_name = kernel
        self.kernel_params = dict(kernel_params or {})
        self._k = _kernel_fn(kernel, kernel_params)
        try:
            self._k(support[:1].to(torch.float64), support[:1].to(torch.float64))
        except TypeError as exc:
            raise ValueError(
                f"kernel_params: {dict(kernel_params or {})} do not fit the {kernel!r} "
                f"kernel ({exc})"
            ) from None
        self.register_buffer("support", support.to(torch.float64))
        self.weights = nn.Parameter(torch.zeros(support.shape[0], dtype=torch.float64))

    @property
    def alpha(self) -> torch.Tensor:
        return self.weights

    @property
    def theta(self) -> torch.Tensor:
        """Primal weights ``theta = sum_j alpha_j phi_j`` (linear kernel only)."""
        if self.kernel_name != "linear":
            raise ValueError(
                f"theta: primal weights exist for the linear kernel only, not {self.kernel_name!r}"
            )
        return self.support.T @ self.weights

    def design_matrix(self, x: torch.Tensor) -> torch.Tensor:
        return self._k(x.to(self.support.dtype), self.support)

    def squared_norm(self) -> torch.Tensor:
        return self.weights @ self._k(self.support, self.support) @ self.weights

    def prior_blocks(self) -> list[tuple[nn.Parameter, torch.Tensor]] | None:
        # w^T K w: H = (K^T + K) / 2 symmetrised, the learner's probe (gradient differences
        # at the unit vectors) bit for bit
        if not self._own_prior(KernelReward):
            return None
        with torch.no_grad():
            K = self._k(self.support, self.support).to(torch.float64)
        half = (K.T + K) / 2
        return [(self.weights, (half + half.T) / 2)]


class LinearEdgeWeights(LinearReward):
    """Primal edge weights ``w(e) = lambda . psi(e)`` (paper Eq. 3); ``lambda`` = ``theta``."""

    @property
    def lam(self) -> torch.Tensor:
        return self.theta


class KernelEdgeWeights(KernelReward):
    """Representer edge weights ``w_beta(e) = sum_j beta_j k_e(psi(e), psi_j)`` (paper Eq. 5).

    ``support`` holds the edge features of the expert's agreeing edges ``E^E``.
    """

    @property
    def beta(self) -> torch.Tensor:
        return self.weights

    @property
    def lam(self) -> torch.Tensor:
        """Primal weights ``lambda = sum_j beta_j psi_j`` (linear kernel only)."""
        return self.theta


class FeatureBlockReward(AffineModel):
    """A sum of kernel models, each on its own block of feature columns, gated by an indicator.

    ``R(x) = sum_j x[g_j] * f_j(x[cols_j])``: component ``j`` sees only columns ``cols_j`` and is
    switched on by the 0/1 indicator column ``g_j`` (``None``: always on). This is how a layered
    MDP gives each stage its own reward, e.g. the grasp MDP's ``R1`` (quadratic kernel on the
    eigenvalue features, at t = 1) plus ``R2`` (Hamming kernel on the collision bits, at t = 2).

    Args:
        components: ``(model, cols, gate)`` triples; ``model`` a :class:`LinearReward` or
            :class:`KernelReward` over ``len(cols)`` features.
    """

    def __init__(self, components: Sequence[tuple[AffineModel, Sequence[int], int | None]]) -> None:
        super().__init__()
        if not components:
            raise ValueError("components: expected at least one (model, cols, gate) triple")
        self.parts = nn.ModuleList([m for m, _, _ in components])
        self.cols = [list(map(int, c)) for _, c, _ in components]
        self.gates = [None if g is None else int(g) for _, _, g in components]

    @property
    def weights(self) -> torch.Tensor:  # type: ignore[override]
        return self.coefficients()

    def _models(self) -> Iterable[AffineModel]:
        # the ModuleList of the components (nn.ModuleList is untyped: its items are Modules)
        return cast("Iterable[AffineModel]", self.parts)

    def coefficients(self) -> torch.Tensor:
        return torch.cat([m.coefficients() for m in self._models()])

    def design_matrix(self, x: torch.Tensor) -> torch.Tensor:
        blocks = []
        for m, cols, gate in zip(self._models(), self.cols, self.gates, strict=False):
            d = m.design_matrix(x[:, cols])
            blocks.append(d if gate is None else x[:, gate : gate + 1] * d)
        return torch.cat(blocks, 1)

    def prior_blocks(self) -> list[tuple[nn.Parameter, torch.Tensor]] | None:
        if not self._own_prior(FeatureBlockReward):
            return None
        blocks: list[tuple[nn.Parameter, torch.Tensor]] = []
        for part in self._models():
            sub = part.prior_blocks()
            if sub is None:
                return None
            blocks += sub
        return blocks

    def squared_norm(self) -> torch.Tensor:
        # at least one component (checked in __init__): a tensor, never sum's start value 0
        return cast(torch.Tensor, sum(m.squared_norm() for m in self._models()))
