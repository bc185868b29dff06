"""The exact SAL policy log-likelihood (paper Eq. 3 / 5) over a policy neighbourhood.

For a deterministic policy ``pi`` with per-pair reward ``R`` and per-edge structure weights
``w`` (from the kernel modules of :mod:`salnet.model.kernels`) the score is

    score(pi) = R_beta(E, pi) + sum_s mu^pi(s) R(s, pi(s)),     R_beta(E, pi) = sum_{e agrees} w_e

with ``mu^pi`` the (discounted) state occupancy. The paper writes the occupancy recursion as
``mu(s) = mu0(s) + gamma sum_s' T(s, pi(s), s') mu(s')``; the occupancy proper, used here, is the
forward recursion ``mu^pi = mu0 + gamma P_pi^T mu^pi`` (for a finite horizon H,
``mu^pi = sum_{t<H} gamma^t (P_pi^T)^t mu0``). Then ``log P(pi) = score(pi) - log Z`` with ``Z``
(Eq. 6) summed over a policy set:

* ``"all"``: every deterministic policy (exact enumeration; refused above ``max_policies``),
  optionally factorised over the weakly connected components of Algorithm 1;
* ``"one_state"``: ``pi`` and its ``sum_s (|A_s| - 1)`` one-state deviations (the paper's choice),
  evaluated exactly *without* re-solving per neighbour: with ``M = (I - gamma P_pi)^-1``,
  ``d = M^T mu0`` and advantage ``A^pi(s, a') = Q^pi(s, a') - V^pi(s)``, the deviation playing
  ``a'`` at ``s`` has return ``J(pi) + d'(s) A^pi(s, a')`` where
  ``d'(s) = d(s) / (1 - gamma (T(s, a') - T(s, pi(s))) . M[:, s])`` (performance-difference lemma
  plus Sherman-Morrison). In a layered finite-horizon MDP ``d'(s) = d(s)``. Its structure term
  changes only on the edges at ``s``. Up to :data:`DENSE_LIMIT` states ``M`` is formed densely;
  above it only a sparse LU of ``I - gamma P_pi`` (occupancy, values) and the entries
  ``M[s'', s]`` at the successors ``s''`` of ``s`` (exact selected inversion,
  :mod:`salnet.model.selected_inverse`), so no ``S x S`` array exists;
* ``"sampled"``: ``pi`` plus seeded random k-state deviations, each evaluated exactly.

Everything is differentiable in ``R`` and ``w`` (hence in the kernel parameters); the occupancies
of fixed policies are constants, computed once when the neighbourhood is built.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal, cast

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import torch

from salnet.checks import check_positive_int
from salnet.model.mdp import ArrayLike, StructuredMDP, weakly_connected_components
from salnet.model.selected_inverse import inverse_entries

logger = logging.getLogger(__name__)

#: Default largest S for the dense inverse of the discounted one-state set (see
#: ``bench/speed.py`` for the crossover with the sparse path).
DENSE_LIMIT = 300
#: Above this fraction of non-zeros in ``P_pi`` the dense inverse is used at any size (a sparse
#: factorisation of a nearly dense matrix only adds overhead).
DENSE_DENSITY = 0.1

PolicySet = Literal["all", "one_state", "sampled"]
POLICY_SETS = ("all", "one_state", "sampled")

__all__ = [
    "POLICY_SETS",
    "PolicyNeighbourhood",
    "enumerate_policies",
    "log_partition_all",
    "occupancy",
    "policy_log_prob",
    "policy_scores",
    "policy_values",
]


# ---------------------------------------------------------------------------- validation
def _per_item(
    name: str, value: ArrayLike, size: int, what: str, device: torch.device
) -> torch.Tensor:
    """A finite float64 tensor of shape (size,) on ``device``, or a ValueError naming ``name``.

    Tensors keep their autograd graph (only dtype and device are converted).
    """
    t = (
        value
        if isinstance(value, torch.Tensor)
        else torch.as_tensor(np.asarray(value, dtype=np.float64))
    )
    if t.dtype.is_complex or t.dtype == torch.bool:
        raise ValueError(f"{name}: expected real numbers, got dtype {t.dtype}")
    t = t.to(device=device, dtype=torch.float64)
    if t.shape != (size,):
        raise ValueError(
            f"{name}: expected one value per {what}, shape ({size},), got {tuple(t.shape)}"
        )
    if not bool(torch.isfinite(t.detach()).all()):
        bad = int((~torch.isfinite(t.detach())).nonzero()[0, 0])
        raise ValueError(f"{name}: entry {bad} is {float(t[bad])}; all entries must be finite")
    return t


def _check_pairs(mdp: StructuredMDP, pairs: torch.Tensor) -> torch.Tensor:
    pairs = torch.as_tensor(pairs)
    if pairs.shape != (mdp.num_states,) or pairs.dtype.is_floating_point:
        raise ValueError(
            f"pairs: expected integer pair indices of shape ({mdp.num_states},) (one per state; "
            "see "
            f"StructuredMDP.policy_pairs), got {pairs.dtype} {tuple(pairs.shape)}"
        )
    if pairs.numel() and (pairs.min() < 0 or pairs.max() >= mdp.num_pairs):
        raise ValueError(f"pairs: indices must lie in [0, {mdp.num_pairs})")
    if not bool(
        (
            mdp.pair_state[pairs.to(mdp.device)] == torch.arange(mdp.num_states, device=mdp.device)
        ).all()
    ):
        raise ValueError(
            "pairs: pairs[s] must be a pair of state s (see StructuredMDP.policy_pairs)"
        )
    return pairs.to(mdp.device)


# ---------------------------------------------------------------------------- policy evaluation
def occupancy(mdp: StructuredMDP, pairs: torch.Tensor) -> torch.Tensor:
    """State occupancy ``mu^pi`` (S,) of the policy playing ``pairs[s]`` at each state.

    Discounted: solves ``(I - gamma P_pi^T) mu = mu0`` (sparse LU). Finite horizon H:
    ``sum_{t<H} gamma^t mu_t`` with ``mu_{t+1} = P_pi^T mu_t``.
    """
    P = mdp.policy_sparse(_check_pairs(mdp, pairs))
    mu0 = mdp.initial.cpu().numpy()
    if mdp.horizon is None:
        A = sp.identity(mdp.num_states, format="csc") - mdp.discount * P.T.tocsc()
        d = spla.spsolve(A, mu0)
    else:
        d, mu, PT = np.zeros_like(mu0), mu0.copy(), P.T.tocsr()
        for t in range(mdp.horizon):
            d += mdp.discount**t * mu
            mu = PT @ mu
    return torch.as_tensor(np.atleast_1d(d), dtype=torch.float64, device=mdp.device)


def policy_values(mdp: StructuredMDP, pairs: torch.Tensor, reward: torch.Tensor) -> torch.Tensor:
    """Values ``V^pi`` (S,) of a stationary policy under per-pair ``reward`` (P,).

    Discounted: ``V = (I - gamma P_pi)^-1 r_pi`` (sparse LU on the CPU, a dense solve on other
    devices; differentiable). Finite horizon:
    the value at time 0, ``V^0`` of the recursion ``V^H = 0``,
    ``V^t = r_pi + gamma P_pi V^{t+1}``.
    """
    pairs = _check_pairs(mdp, pairs)
    reward = _per_item("reward", reward, mdp.num_pairs, "state-action pair", mdp.device)
    r_pi = reward[pairs]
    if mdp.horizon is None and mdp.device.type == "cpu":
        A = sp.identity(mdp.num_states, format="csr") - mdp.discount * mdp.policy_sparse(pairs)
        return _SparseSolve.apply(r_pi, spla.splu(A.tocsc()))
    if mdp.horizon is None:
        A = torch.eye(mdp.num_states, dtype=reward.dtype, device=reward.device)
        A = A - mdp.discount * mdp.policy_matrix(pairs).to(reward.dtype)
        return torch.linalg.solve(A, r_pi)
    V = torch.zeros_like(r_pi)
    for _ in range(mdp.horizon):
        V = r_pi + mdp.discount * mdp.expected_next(V)[pairs]
    return V


class _SparseSolve(torch.autograd.Function):
    """``x = A^-1 b`` with a scipy ``splu`` factor of a constant ``A``; differentiable in ``b``
    (``grad_b = A^-T grad_x``, the transposed solve with the same factor). ``b``: (S,) or (S, D)."""

    @staticmethod
    def forward(ctx: Any, b: torch.Tensor, lu: spla.SuperLU) -> torch.Tensor:
        ctx.lu = lu
        x = lu.solve(np.ascontiguousarray(b.detach().cpu().numpy()))
        return torch.as_tensor(x, dtype=b.dtype, device=b.device)

    @staticmethod
    def backward(ctx: Any, g: torch.Tensor) -> tuple[torch.Tensor, None]:
        y = ctx.lu.solve(np.ascontiguousarray(g.detach().cpu().numpy()), trans="T")
        return torch.as_tensor(y, dtype=g.dtype, device=g.device), None


def _dense_solve(A: torch.Tensor, B: torch.Tensor) -> torch.Tensor:
    """``A^-1 B`` for constant (non-differentiable) dense systems, batched over leading dims.

    On the CPU this goes through numpy's LAPACK: torch 2.13's bundled MKL ``getrf``/``getri``
    intermittently reports "Parameter 6 was incorrect on entry to DLASWP" and stalls for minutes
    with two OpenMP threads on a loaded two-core machine. On other devices it is
    ``torch.linalg.solve``.
    """
    if A.device.type != "cpu":
        return torch.linalg.solve(A, B)
    A_np, B_np = A.detach().numpy(), B.detach().numpy()
    if B_np.ndim == A_np.ndim - 1:
        out = np.linalg.solve(A_np, B_np[..., None])[..., 0]
    else:
        out = np.linalg.solve(A_np, B_np)
    return torch.from_numpy(np.ascontiguousarray(out))


def _bincount_columns(index: np.ndarray, weights: np.ndarray, n: int) -> np.ndarray:
    """``zeros(n, ...).index_add(0, index, weights)`` per column by ``bincount`` (both add in
    the order of ``index``: the same bits); ``weights`` (m,) or (m, D)."""
    if weights.ndim == 1:
        return np.bincount(index, weights=weights, minlength=n)
    out = np.empty((n, weights.shape[1]))
    for j in range(weights.shape[1]):
        out[:, j] = np.bincount(index, weights=weights[:, j], minlength=n)
    return out


def _agreement(mdp: StructuredMDP, actions: torch.Tensor) -> torch.Tensor:
    """``[pi(i) == pi(j)]`` for every edge; actions (..., S) -> (..., E) float."""
    e = mdp.edges
    return (actions[..., e[:, 0]] == actions[..., e[:, 1]]).to(torch.float64)


def _batched_occupancy(
    mdp: StructuredMDP, pair_batch: torch.Tensor, chunk_bytes: float = 2e8
) -> torch.Tensor:
    """Exact occupancies (B, S) of B policies given as pair indices (B, S), by re-solving each.

    Batched dense solves up to :data:`DENSE_LIMIT` states; above it one sparse solve per policy
    (:func:`occupancy`), so no ``S x S`` array is formed.
    """
    S, out = mdp.num_states, []
    if S > DENSE_LIMIT:
        occs = [occupancy(mdp, p) for p in pair_batch]
        return (
            torch.stack(occs) if occs else torch.zeros(0, S, dtype=torch.float64, device=mdp.device)
        )
    chunk = max(1, int(chunk_bytes // (8 * S * S)))
    mu0 = mdp.initial
    for start in range(0, pair_batch.shape[0], chunk):
        pb = pair_batch[start : start + chunk]
        B = pb.shape[0]
        row_of_pair = torch.full((B, mdp.num_pairs), -1, dtype=torch.long, device=mdp.device)
        row_of_pair.scatter_(1, pb, torch.arange(S, device=mdp.device).expand(B, S).contiguous())
        rows = row_of_pair[:, mdp.trans_pair]  # (B, nnz)
        b_idx, i_idx = (rows >= 0).nonzero(as_tuple=True)
        Pm = torch.zeros(B, S, S, dtype=torch.float64, device=mdp.device)
        Pm.index_put_(
            (b_idx, rows[b_idx, i_idx], mdp.trans_next[i_idx]),
            mdp.trans_prob[i_idx],
            accumulate=True,
        )
        if mdp.horizon is None:
            A = torch.eye(S, dtype=torch.float64, device=mdp.device) - mdp.discount * Pm.transpose(
                1, 2
            )
            out.append(_dense_solve(A, mu0.expand(B, S)))
        else:
            d, mu = torch.zeros(B, S, dtype=torch.float64, device=mdp.device), mu0.expand(B, S)
            for t in range(mdp.horizon):
                d = d + mdp.discount**t * mu
                mu = torch.einsum("bs,bst->bt", mu, Pm)
            out.append(d)
    return torch.cat(out) if out else torch.zeros(0, S, dtype=torch.float64, device=mdp.device)


@dataclass(frozen=True)
class _Explicit:
    """Policies with precomputed occupancies: score_b = sum_s occ[b,s] R[pairs[b,s]] +
    agree[b].w."""

    pairs: torch.Tensor  # (B, S)
    occ: torch.Tensor  # (B, S)
    agree: torch.Tensor  # (B, E)

    @classmethod
    def build(cls, mdp: StructuredMDP, pairs: torch.Tensor) -> _Explicit:
        return cls(pairs, _batched_occupancy(mdp, pairs), _agreement(mdp, mdp.pair_action[pairs]))

    def scores(self, reward: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        """Scores (B,) for reward (P,) and w (E,), or (B, D) for D columns (P, D) and (E, D)."""
        if reward.dim() == 2:
            return torch.einsum("bs,bsd->bd", self.occ, reward[self.pairs]) + self.agree @ w
        return (self.occ * reward[self.pairs]).sum(-1) + self.agree @ w


def policy_scores(
    mdp: StructuredMDP, policies: torch.Tensor, reward: torch.Tensor, edge_weights: torch.Tensor
) -> torch.Tensor:
    """Unnormalised log-probabilities (Eq. 4) of B policies given as actions (B, S) -> (B,)."""
    policies = torch.as_tensor(policies)
    if policies.dim() == 1:
        policies = policies[None]
    pairs = torch.stack([mdp.policy_pairs(p) for p in policies])
    reward = _per_item("reward", reward, mdp.num_pairs, "state-action pair", mdp.device)
    w = _per_item("edge_weights", edge_weights, mdp.num_edges, "edge", mdp.device)
    return _Explicit.build(mdp, pairs).scores(reward, w)


# ---------------------------------------------------------------------------- enumeration
def enumerate_policies(
    mdp: StructuredMDP, base_pairs: torch.Tensor, states: np.ndarray, max_policies: int
) -> torch.Tensor:
    """All policies that agree with ``base_pairs`` outside ``states``, as pair indices (B, S)."""
    counts = mdp.num_valid_actions.cpu().numpy()[states]
    total = math.prod(int(c) for c in counts)
    if total > max_policies:
        raise ValueError(
            f"policy_set='all': {total:.3g} policies on {len(states)} states exceed "
            f"max_policies={max_policies}; use policy_set='one_state' or 'sampled', or raise the "
            "limit"
        )
    grids = np.meshgrid(*[np.arange(c) for c in counts], indexing="ij")
    offsets = np.stack([g.ravel() for g in grids], axis=1) if len(states) else np.zeros((1, 0), int)
    out = base_pairs.expand(total, -1).clone()
    ptr = mdp.state_ptr.cpu().numpy()[states]
    cols = torch.as_tensor(states, dtype=torch.long, device=out.device)
    out[:, cols] = torch.as_tensor(ptr + offsets, dtype=torch.long, device=out.device)
    return out


def log_partition_all(
    mdp: StructuredMDP,
    reward: torch.Tensor,
    edge_weights: torch.Tensor,
    *,
    factorise: bool = True,
    max_policies: int = 2**16,
) -> torch.Tensor:
    """``log Z`` of Eq. 6 over *all* deterministic policies, by exact enumeration.

    With ``factorise=True`` the state space is first split into the weakly connected components
    of Algorithm 1; since neither transitions nor edges cross components, scores add over them and
    ``log Z = sum_C log Z_C``. Enumerating the policies that vary on ``C`` only (the others fixed
    to a base policy ``pi0``) gives ``logsumexp_C = log Z_C + score_{-C}(pi0)``, hence
    ``log Z = sum_C logsumexp_C - (n_C - 1) score(pi0)``; the cost drops from
    ``prod_s |A_s|`` to ``sum_C prod_{s in C} |A_s|`` policies.
    """
    base = mdp.state_ptr[:-1].clone()  # pi0: each state's first valid action
    if not factorise:
        pairs = enumerate_policies(mdp, base, np.arange(mdp.num_states), max_policies)
        return torch.logsumexp(_Explicit.build(mdp, pairs).scores(reward, edge_weights), 0)
    n, labels = weakly_connected_components(mdp)
    total = reward.new_zeros(())
    for c in range(n):
        pairs = enumerate_policies(mdp, base, np.nonzero(labels == c)[0], max_policies)
        total = total + torch.logsumexp(_Explicit.build(mdp, pairs).scores(reward, edge_weights), 0)
    score0 = _Explicit.build(mdp, base[None]).scores(reward, edge_weights)[0]
    return total - (n - 1) * score0


# ---------------------------------------------------------------------------- neighbourhood
class PolicyNeighbourhood:
    """Everything about ``log P(pi)`` that does not depend on the parameters, built once.

    Args:
        mdp: the structured MDP.
        policy: (S,) actions of the demonstrated (or completed) deterministic policy.
        policy_set: ``"one_state"`` (default), ``"all"`` or ``"sampled"``.
        states: states at which deviations are taken (the demonstrated states ``S^E``); default all.
        num_samples: number of sampled policies for ``"sampled"``.
        deviations: k, states changed per sampled policy.
        generator: ``torch.Generator`` for ``"sampled"`` (seeded; default seed 0).
        max_policies: enumeration limit for ``"all"``.
        dense_limit: largest S for which the discounted one-state set forms the dense
            ``M = (I - gamma P_pi)^-1`` (at any S when more than :data:`DENSE_DENSITY` of
            ``P_pi`` is non-zero); above it (never refused) ``M`` is not formed: one sparse
            LU of ``I - gamma P_pi`` gives the occupancy and the values, and the entries
            ``M[s'', s]`` the Sherman-Morrison denominators need (``s''`` a successor of ``s``)
            come exactly from :func:`salnet.model.selected_inverse.inverse_entries`.
        sparse_inverse: its ``method`` (``"auto"``, ``"levels"``, ``"columns"``).

    Calling the object with per-pair rewards (P,) and per-edge weights (E,) returns the scalar
    ``log P(pi)`` (differentiable). :meth:`deviation_scores` returns ``score(pi') - score(pi)``
    for each policy ``pi'`` of the set other than ``pi``.
    """

    def __init__(
        self,
        mdp: StructuredMDP,
        policy: ArrayLike,
        policy_set: PolicySet = "one_state",
        *,
        states: ArrayLike | None = None,
        num_samples: int = 256,
        deviations: int = 1,
        generator: torch.Generator | None = None,
        max_policies: int = 2**16,
        dense_limit: int = DENSE_LIMIT,
        sparse_inverse: str = "auto",
    ) -> None:
        if policy_set not in POLICY_SETS:
            raise ValueError(f"policy_set: expected one of {POLICY_SETS}, got {policy_set!r}")
        if policy_set == "sampled":
            num_samples = check_positive_int("num_samples", num_samples)
            deviations = check_positive_int("deviations", deviations)
        self.mdp, self.policy_set = mdp, policy_set
        self.pairs = mdp.policy_pairs(policy)
        self.actions = mdp.pair_action[self.pairs]
        if states is None:
            dev_states = np.arange(mdp.num_states)
        else:
            raw = np.asarray(states.detach().cpu() if isinstance(states, torch.Tensor) else states)
            if raw.ndim != 1 or (raw.size and raw.dtype.kind not in "iu"):
                raise ValueError(
                    f"states: expected a 1-D array of integer states, got {raw.dtype} {raw.shape}"
                )
            dev_states = np.unique(raw.astype(np.int64))
            if dev_states.size and (dev_states.min() < 0 or dev_states.max() >= mdp.num_states):
                raise ValueError(f"states: indices must lie in [0, {mdp.num_states})")
        self.states = dev_states
        self.agree = _agreement(mdp, self.actions)
        self._layered = False
        self._maps: _CpuMaps | None = None
        self._layered_maps: tuple[Any, ...] | None = None
        self._explicit: _Explicit | None = None
        self._occupancy: torch.Tensor | None = None
        if policy_set == "all":
            pairs = enumerate_policies(mdp, self.pairs, dev_states, max_policies)
            keep = (pairs != self.pairs).any(1)
            self._explicit = _Explicit.build(mdp, pairs[keep])
        elif policy_set == "sampled":
            self._explicit = _Explicit.build(
                mdp,
                self._sample(
                    num_samples, deviations, generator or torch.Generator().manual_seed(0)
                ),
            )
        else:
            self._build_one_state(dense_limit, sparse_inverse)
        self.num_policies = 1 + self.num_deviations
        if self._occupancy is None:
            self._occupancy = occupancy(mdp, self.pairs)
        self.occupancy = self._occupancy

    @property
    def num_deviations(self) -> int:
        if self._explicit is not None:
            return int(self._explicit.pairs.shape[0])
        return int(self.nb_pair.numel())

    # -------------------------------------------------------------- sampled
    def _sample(self, n: int, k: int, gen: torch.Generator) -> torch.Tensor:
        mdp = self.mdp
        counts = mdp.num_valid_actions[self.states].cpu()
        cand = torch.as_tensor(self.states)[counts > 1]
        if len(cand) == 0 or n < 1:
            return self.pairs[None][:0]
        if not 1 <= k <= len(cand):
            raise ValueError(
                f"deviations: expected 1 <= k <= {len(cand)} (states with a choice), got {k}"
            )
        out = self.pairs.expand(n, -1).clone().cpu()
        for b in range(n):
            s = cand[torch.randperm(len(cand), generator=gen)[:k]]
            nval = mdp.num_valid_actions[s].cpu()
            own = self.pairs[s].cpu() - mdp.state_ptr[s].cpu()
            shift = 1 + (torch.rand(len(s), generator=gen, dtype=torch.float64) * (nval - 1)).long()
            out[b, s] = mdp.state_ptr[s].cpu() + (own + shift) % nval
        return torch.unique(out.to(mdp.device), dim=0)

    # -------------------------------------------------------------- one-state (fast, exact)
    def _build_one_state(self, dense_limit: int, sparse_inverse: str) -> None:
        mdp, S = self.mdp, self.mdp.num_states
        self._lu: spla.SuperLU | None = None
        on_cpu = mdp.device.type == "cpu"
        if on_cpu:  # integer bookkeeping in numpy (exact: the same indices as in torch)
            in_dev_np = np.zeros(S, dtype=bool)
            in_dev_np[self.states] = True
            own_np = np.zeros(mdp.num_pairs, dtype=bool)
            own_np[self.pairs.numpy()] = True
            nb = torch.from_numpy(
                np.flatnonzero(in_dev_np[mdp.pair_state.numpy()] & ~own_np).astype(np.int64)
            )
            dense = S <= dense_limit or int(own_np[mdp.trans_pair.numpy()].sum()) > (
                DENSE_DENSITY * S * S
            )
        else:
            in_dev = torch.zeros(S, dtype=torch.bool, device=mdp.device)
            in_dev[torch.as_tensor(self.states, dtype=torch.long, device=mdp.device)] = True
            own = torch.zeros(mdp.num_pairs, dtype=torch.bool, device=mdp.device)
            own[self.pairs] = True
            nb = (in_dev[mdp.pair_state] & ~own).nonzero(as_tuple=True)[0]
            dense = S <= dense_limit or int(own[mdp.trans_pair].sum()) > DENSE_DENSITY * S * S
        self.nb_pair, self.nb_state = nb, mdp.pair_state[nb]
        self._layered = False
        if mdp.horizon is not None:
            try:
                self._time = torch.as_tensor(mdp.layers(), device=mdp.device)
                self._layered = True
            except ValueError as exc:
                logger.info(
                    "one_state set on a non-layered finite-horizon MDP: re-solving (%s)", exc
                )
                pairs = self.pairs.expand(len(nb), -1).clone()
                pairs[torch.arange(len(nb)), self.nb_state] = nb
                self._explicit = _Explicit.build(mdp, pairs)
                return
            d = occupancy(mdp, self.pairs)
            self._occupancy = d
            self.nb_occ = d[self.nb_state]
        elif dense and on_cpu:
            d, tm = self._dense_one_state_cpu()
        elif dense:
            A = torch.eye(S, dtype=torch.float64, device=mdp.device)
            A = A - mdp.discount * mdp.policy_matrix(self.pairs)
            M = _dense_solve(A, torch.eye(S, dtype=torch.float64, device=mdp.device))
            self._M = M
            d = M.T @ mdp.initial
            # tm[p] = T(p, :) . M[:, state(p)]
            tm = torch.zeros(mdp.num_pairs, dtype=torch.float64, device=mdp.device).index_add(
                0,
                mdp.trans_pair,
                mdp.trans_prob * M[mdp.trans_next, mdp.pair_state[mdp.trans_pair]],
            )
        else:
            d, tm = self._sparse_one_state(nb, sparse_inverse)
        if mdp.horizon is None:
            self._occupancy = d
            u = mdp.discount * (tm[nb] - tm[self.pairs[self.nb_state]])
            denom = 1.0 - u
            assert bool((denom > 0).all()), "Sherman-Morrison denominator must be positive"
            self.nb_occ = d[self.nb_state] / denom
        # structure: delta_n = sum_{e at s_n} w_e ([a' == pi(o)] - [pi(s) == pi(o)])
        # (integer bookkeeping in numpy: a few microseconds per operation instead of torch's
        # dispatch; the results are exact, so identical to the torch formulation)
        e = mdp.edges.cpu().numpy()
        ne = len(e)
        node = np.concatenate([e[:, 0], e[:, 1]])
        other = np.concatenate([e[:, 1], e[:, 0]])
        edge = np.concatenate([np.arange(ne), np.arange(ne)])
        order = np.argsort(node, kind="stable")
        node, other, edge = node[order], other[order], edge[order]
        deg = np.bincount(node, minlength=S)
        ptr = np.concatenate([[0], np.cumsum(deg)])
        nb_state, actions = self.nb_state.cpu().numpy(), self.actions.cpu().numpy()
        reps = deg[nb_state]
        rep = np.repeat(np.arange(len(nb_state)), reps)
        start = np.repeat(ptr[nb_state] - np.cumsum(reps) + reps, reps)
        pos = start + np.arange(len(rep), dtype=np.int64)
        a_new = mdp.pair_action.cpu().numpy()[nb.cpu().numpy()][rep]
        a_old = actions[nb_state][rep]
        a_o = actions[other[pos]]
        as_long = lambda x: torch.as_tensor(x, dtype=torch.long, device=mdp.device)
        self._rep, self._edge = as_long(rep), as_long(edge[pos])
        self._coef = torch.as_tensor(
            (a_new == a_o).astype(np.float64) - (a_old == a_o).astype(np.float64),
            device=mdp.device,
        )

    def _dense_one_state_cpu(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Occupancy ``d`` (S,) and ``tm[p] = T(p, :) . M[:, state(p)]`` (P,) with the dense
        ``M = (I - gamma P_pi)^-1`` (kept in ``self._M``) on the CPU, in numpy: the same
        floating-point operations as the torch formulation (``P_pi`` accumulated in the
        transition order, ``solve(A, I)`` (as ``inv``), ``M^T mu0`` by torch's matmul, ``tm``
        summed in the transition order), without torch's per-operation dispatch."""
        mdp, S = self.mdp, self.mdp.num_states
        tp, nxt = mdp.trans_pair.numpy(), mdp.trans_next.numpy()
        prob, pair_state = mdp.trans_prob.numpy(), mdp.pair_state.numpy()
        row_of_pair = np.full(mdp.num_pairs, -1, dtype=np.int64)
        row_of_pair[self.pairs.numpy()] = np.arange(S)
        rows = row_of_pair[tp]
        keep = rows >= 0
        # P_pi summed in the transition order (bincount adds its weights in order), then
        # A = I - gamma P_pi in place: -(gamma p) off the diagonal, 1 - gamma p on it
        keys = rows[keep] * S + nxt[keep]
        flat: np.ndarray
        if keys.size < 2 or bool((keys[1:] > keys[:-1]).all()):  # no repeated (s, s'): as is
            flat = np.zeros(S * S)
            flat[keys] = prob[keep]
        else:
            flat = np.bincount(keys, weights=prob[keep], minlength=S * S)
        flat *= -mdp.discount
        A = flat.reshape(S, S)
        A.flat[:: S + 1] += 1.0
        M = torch.from_numpy(np.linalg.inv(A))  # LAPACK gesv with B = I: solve(A, I) bit for bit
        self._M = M
        d = M.T @ mdp.initial
        Mn = M.numpy()
        tm = np.bincount(tp, weights=prob * Mn[nxt, pair_state[tp]], minlength=mdp.num_pairs)
        return d, torch.from_numpy(tm)

    def _sparse_one_state(self, nb: torch.Tensor, method: str) -> tuple[torch.Tensor, torch.Tensor]:
        """Occupancy ``d`` (S,) and ``tm[p] = T(p, :) . M[:, state(p)]`` for the pairs of the
        one-state set, without forming ``M``: a sparse LU of ``A = I - gamma P_pi`` (kept for the
        values) and the entries ``M[s'', s]`` at the successors ``s''`` of those pairs."""
        mdp = self.mdp
        A = (
            sp.identity(mdp.num_states, format="csr") - mdp.discount * mdp.policy_sparse(self.pairs)
        ).tocsc()
        self._lu = spla.splu(A)
        d = self._lu.solve(mdp.initial.cpu().numpy(), trans="T")
        wanted = np.zeros(mdp.num_pairs, dtype=bool)
        wanted[nb.cpu().numpy()] = True
        wanted[self.pairs[self.nb_state].cpu().numpy()] = True
        tp = mdp.trans_pair.cpu().numpy()
        k = np.flatnonzero(wanted[tp])
        rows = mdp.trans_next.cpu().numpy()[k]
        cols = mdp.pair_state.cpu().numpy()[tp[k]]
        vals = inverse_entries(A, rows, cols, method=method, dense_limit=0)
        tm = np.bincount(
            tp[k], weights=mdp.trans_prob.cpu().numpy()[k] * vals, minlength=mdp.num_pairs
        )
        as_t = lambda x: torch.as_tensor(x, dtype=torch.float64, device=mdp.device)
        return as_t(d), as_t(tm)

    def _values(self, reward: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(V at each neighbour's state, Q of each neighbour pair) under ``reward``.

        ``reward`` is (P,) or (P, D) (D reward columns at once; both are linear in it).
        """
        mdp = self.mdp
        if not self._layered:
            V = (
                self._M @ reward[self.pairs]
                if self._lu is None
                else _SparseSolve.apply(reward[self.pairs], self._lu)
            )
            Q = reward[self.nb_pair] + mdp.discount * mdp.expected_next(V)[self.nb_pair]
            return V[self.nb_state], Q
        # layered finite horizon: V^t for t = H..0, read at each state's own time step
        assert mdp.horizon is not None  # _layered is set for finite-horizon MDPs only
        r_pi = reward[self.pairs]
        backward = [torch.zeros_like(r_pi)]
        for _ in range(mdp.horizon):
            backward.append(r_pi + mdp.discount * mdp.expected_next(backward[-1])[self.pairs])
        Vs = torch.stack(backward[::-1])  # Vs[t] = V^t, t = 0..H
        t = self._time[self.nb_state].clamp(min=0)
        nxt = torch.stack(
            [mdp.expected_next(Vs[i])[self.nb_pair] for i in range(1, mdp.horizon + 1)]
        )
        Q = reward[self.nb_pair] + mdp.discount * nxt[t, torch.arange(len(t))]
        return Vs[t, self.nb_state], Q

    def deviation_scores(self, reward: torch.Tensor, edge_weights: torch.Tensor) -> torch.Tensor:
        """``score(pi') - score(pi)`` (N,) for every other policy ``pi'`` of the set.

        Raises:
            ValueError: ``reward`` is not a finite (P,) vector or ``edge_weights`` a finite (E,)
                one.
        """
        reward, edge_weights = self._check(reward, edge_weights)
        return self._linear_scores(reward, edge_weights)

    def deviation_design(
        self, reward_design: torch.Tensor, edge_design: torch.Tensor
    ) -> torch.Tensor:
        """The deviation scores as a linear map: ``G`` (N, D) with column ``j`` the scores of
        reward ``reward_design[:, j]`` and edge weights ``edge_design[:, j]``.

        Every deviation score is linear in ``(R, w)`` (the occupancies of the fixed policies are
        constants), so for rewards and edge weights that are affine in parameters ``x``,
        ``R = R0 + J_R x`` and ``w = w0 + J_w x``, the scores are
        ``deviation_scores(R0, w0) + deviation_design(J_R, J_w) @ x`` (what the learner's
        fixed-design fast path optimises).

        Args:
            reward_design: (P, D) float64.
            edge_design: (E, D) float64.

        Returns:
            (N, D) float64, not differentiable (a constant of the neighbourhood).

        Raises:
            ValueError: for wrong shapes or non-finite entries.
        """
        mdp = self.mdp
        R = torch.as_tensor(reward_design, dtype=torch.float64, device=mdp.device).detach()
        W = torch.as_tensor(edge_design, dtype=torch.float64, device=mdp.device).detach()
        if (
            R.dim() != 2
            or W.dim() != 2
            or R.shape[0] != mdp.num_pairs
            or W.shape[0] != mdp.num_edges
            or R.shape[1] != W.shape[1]
        ):
            raise ValueError(
                f"deviation_design: expected reward_design ({mdp.num_pairs}, D) and edge_design "
                f"({mdp.num_edges}, D), got {tuple(R.shape)} and {tuple(W.shape)}"
            )
        if not (bool(torch.isfinite(R).all()) and bool(torch.isfinite(W).all())):
            raise ValueError("deviation_design: reward_design and edge_design must be finite")
        return self._linear_scores(R, W)

    def _linear_scores(self, reward: torch.Tensor, edge_weights: torch.Tensor) -> torch.Tensor:
        """Deviation scores (N,) for rewards (P,) and edge weights (E,), or (N, D) for D columns
        (P, D) and (E, D)."""
        if self._explicit is not None:
            base = self.occupancy @ reward[self.pairs] + self.agree @ edge_weights
            return self._explicit.scores(reward, edge_weights) - base
        if (
            not self._layered
            and reward.device.type == "cpu"
            and not (
                torch.is_grad_enabled() and (reward.requires_grad or edge_weights.requires_grad)
            )
            and reward.dim() <= 2
            and reward.dtype == edge_weights.dtype == torch.float64
        ):
            return self._linear_scores_cpu(reward, edge_weights)
        col = (slice(None),) + (None,) * (reward.dim() - 1)  # broadcast (N,) over columns
        V, Q = self._values(reward)
        delta_return = self.nb_occ[col] * (Q - V)
        delta_struct = torch.zeros_like(delta_return).index_add(
            0, self._rep, self._coef[col] * edge_weights[self._edge]
        )
        return delta_return + delta_struct

    def _linear_scores_cpu(self, reward: torch.Tensor, edge_weights: torch.Tensor) -> torch.Tensor:
        """:meth:`_linear_scores` of the one-state set for constant CPU inputs, the sums in
        numpy: the same floating-point operations in the same order (``V`` by the same torch
        matmul or LU solve, then per column the in-order ``bincount`` of what ``index_add``
        summed in order), so the same bits, without torch's per-operation dispatch."""
        mdp = self.mdp
        r, w = reward.detach().numpy(), edge_weights.detach().numpy()
        pairs, nb_pair = self.pairs.numpy(), self.nb_pair.numpy()
        if self._lu is None:
            V = (self._M @ reward.detach()[self.pairs]).numpy()
        else:
            V = self._lu.solve(np.ascontiguousarray(r[pairs]))
        tp, nxt, prob = mdp.trans_pair.numpy(), mdp.trans_next.numpy(), mdp.trans_prob.numpy()
        contrib = V[nxt] * (prob if V.ndim == 1 else prob[:, None])
        rep, coef, edge = self._rep.numpy(), self._coef.numpy(), self._edge.numpy()
        struct = coef * w[edge] if w.ndim == 1 else coef[:, None] * w[edge]
        nxt_v = _bincount_columns(tp, contrib, mdp.num_pairs)
        summed = _bincount_columns(rep, struct, len(nb_pair))
        Q = r[nb_pair] + mdp.discount * nxt_v[nb_pair]
        occ = self.nb_occ.numpy()
        delta_return = (occ if Q.ndim == 1 else occ[:, None]) * (Q - V[self.nb_state.numpy()])
        return torch.from_numpy(delta_return + summed)

    def __call__(self, reward: torch.Tensor, edge_weights: torch.Tensor) -> torch.Tensor:
        """``log P(pi)`` (scalar tensor) of Eq. 3 with Z over the policy set."""
        dev = self.deviation_scores(reward, edge_weights)
        return -torch.logsumexp(torch.cat([dev.new_zeros(1), dev]), 0)

    def log_prob(self, reward: torch.Tensor, edge_weights: torch.Tensor) -> torch.Tensor:
        """``log P(pi)`` of Eq. 3, the same value as :meth:`__call__` (bit for bit), with its
        gradient in ``(R, w)`` from the closed-form adjoint of the deviation scores.

        The deviation scores ``z`` are linear in ``(R, w)`` and ``d log P / d z = -softmax(0,
        z)``, so ``d log P / d(R, w) = -(dz / d(R, w))^T p`` is one transposed pass
        (:meth:`_scores_adjoint`: scatters and one transposed solve with the factor already
        held) instead of an autograd graph through the policy evaluation. The reward and edge
        modules then receive it by their own backward (a vector-Jacobian product), which is
        what the learner's autograd path (Eq. 5 through any ``nn.Module``) runs. Differentiable
        once (no second derivatives); a layered finite-horizon set, or inputs that need no
        gradient, go through :meth:`__call__`.
        """
        if not (
            isinstance(reward, torch.Tensor)
            and isinstance(edge_weights, torch.Tensor)
            and torch.is_grad_enabled()
            and (reward.requires_grad or edge_weights.requires_grad)
            and not (self._layered and reward.device.type != "cpu")
        ):
            return self(reward, edge_weights)
        reward, edge_weights = self._check(reward, edge_weights)
        return cast(
            torch.Tensor,
            _AdjointLogProb.apply(
                reward, edge_weights, self._log_prob_forward, self._scores_adjoint
            ),
        )

    def _log_prob_forward(
        self, reward: torch.Tensor, edge_weights: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(log P(pi), softmax(0, z)[1:])`` at detached ``(R, w)``: on the CPU the one-state
        set runs on :meth:`_cpu_maps` (scipy, no torch op per term), otherwise
        :meth:`_linear_scores`."""
        if self._explicit is None and not self._layered and reward.device.type == "cpu":
            dev = self._cpu_maps().scores(reward.numpy(), edge_weights.numpy())
            m = max(0.0, float(dev.max(initial=0.0)))
            lse = m + math.log(math.exp(-m) + float(np.exp(dev - m).sum()))
            return reward.new_tensor(-lse), torch.from_numpy(np.exp(dev - lse))
        dev_t = self._linear_scores(reward, edge_weights)
        z = torch.cat([dev_t.new_zeros(1), dev_t])
        lse_t = torch.logsumexp(z, 0)
        return -lse_t, torch.exp(z - lse_t)[1:]

    def _scores_adjoint(self, g: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``((dz/dR)^T g (P,), (dz/dw)^T g (E,))`` for the deviation scores ``z`` (N,) of
        :meth:`_linear_scores` and a vector ``g`` (N,): the transpose of that linear map, term
        by term. Not for the layered finite-horizon set."""
        mdp = self.mdp
        P, E = mdp.num_pairs, mdp.num_edges
        g = g.to(torch.float64)
        if self._layered:
            return self._layered_adjoint_cpu(g)
        if self._explicit is None and g.device.type == "cpu":
            return self._scores_adjoint_cpu(g)
        if self._explicit is not None:
            ex = self._explicit
            total = g.sum()
            g_r = g.new_zeros(P).index_add(
                0, ex.pairs.reshape(-1), (g[:, None] * ex.occ).reshape(-1)
            )
            g_r = g_r.index_add(0, self.pairs, -total * self.occupancy)
            return g_r, ex.agree.T @ g - total * self.agree
        # z = nb_occ * (Q - V[nb_state]) + struct,  Q = R[nb] + gamma (T V)[nb],  V = M R[pi]
        a = self.nb_occ * g
        g_r = g.new_zeros(P).index_add(0, self.nb_pair, a)  # through R[nb]
        g_next = mdp.discount * g_r  # through gamma (T V)[nb]: the same scatter, scaled
        g_v = g.new_zeros(mdp.num_states).index_add(
            0, mdp.trans_next, mdp.trans_prob * g_next[mdp.trans_pair]
        )
        g_v = g_v.index_add(0, self.nb_state, -a)  # through -V[nb_state]
        if self._lu is None:
            g_pi = self._M.T @ g_v
        else:
            y = self._lu.solve(np.ascontiguousarray(g_v.cpu().numpy()), trans="T")
            g_pi = torch.as_tensor(y, dtype=torch.float64, device=g.device)
        g_r = g_r.index_add(0, self.pairs, g_pi)
        g_w = g.new_zeros(E).index_add(0, self._edge, self._coef * g[self._rep])
        return g_r, g_w

    def _check(
        self, reward: ArrayLike, edge_weights: ArrayLike
    ) -> tuple[torch.Tensor, torch.Tensor]:
        mdp = self.mdp
        return (
            _per_item("reward", reward, mdp.num_pairs, "state-action pair", mdp.device),
            _per_item("edge_weights", edge_weights, mdp.num_edges, "edge", mdp.device),
        )

    def _cpu_maps(self) -> _CpuMaps:
        """The one-state deviation scores as precomputed scipy maps (built once, on the CPU):
        ``z = nb_occ * R[nb] + K V + C w`` with ``V = M R[pi]`` (dense ``M`` or the sparse
        LU), ``K = diag(nb_occ) (gamma T[nb] - 1[nb_state])`` (N, S) and ``C`` (N, E) the
        structure coefficients: the same linear map as :meth:`_linear_scores`."""
        if self._maps is None:
            mdp = self.mdp
            N, S = self.num_deviations, mdp.num_states
            occ = self.nb_occ.cpu().numpy()
            dev_of_pair = np.full(mdp.num_pairs, -1, dtype=np.int64)
            dev_of_pair[self.nb_pair.cpu().numpy()] = np.arange(N)
            tp = dev_of_pair[mdp.trans_pair.cpu().numpy()]
            k = tp >= 0
            K = sp.csr_matrix(
                (
                    np.concatenate(
                        [mdp.discount * occ[tp[k]] * mdp.trans_prob.cpu().numpy()[k], -occ]
                    ),
                    (
                        np.concatenate([tp[k], np.arange(N)]),
                        np.concatenate(
                            [mdp.trans_next.cpu().numpy()[k], self.nb_state.cpu().numpy()]
                        ),
                    ),
                ),
                shape=(N, S),
            )
            C = sp.csr_matrix(
                (self._coef.cpu().numpy(), (self._rep.cpu().numpy(), self._edge.cpu().numpy())),
                shape=(N, mdp.num_edges),
            )
            M = None if self._lu is not None else np.ascontiguousarray(self._M.cpu().numpy())
            self._maps = _CpuMaps(
                occ,
                self.nb_pair.cpu().numpy(),
                self.pairs.cpu().numpy(),
                K,
                C,
                M,
                self._lu,
                mdp.num_pairs,
            )
        return self._maps

    def _layered_adjoint_cpu(self, g: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`_scores_adjoint` of the layered finite-horizon one-state set (CPU).

        Forward (:meth:`_values`): ``B_0 = 0``, ``B_{k+1} = R[pi] + gamma P_pi B_k`` for
        ``k < H``, ``V^t = B_{H-t}``; deviation ``n`` at state ``s_n`` of time ``t_n`` scores
        ``d(s_n) (R[nb_n] + gamma T(nb_n) . V^{t_n+1} - V^{t_n}(s_n))`` plus its structure term.
        The adjoint scatters ``a = d(s_n) g`` into ``R[nb]``, ``gamma T(nb_n)^T a_n`` into
        ``V^{t_n+1}`` and ``-a_n`` into ``V^{t_n}(s_n)``, then runs the recursion backwards
        (``gB_{k-1} += gamma P_pi^T gB_k``, ``R[pi]`` collecting every ``gB_k``).
        """
        mdp = self.mdp
        assert mdp.horizon is not None  # _layered is set for finite-horizon MDPs only
        H, S, gamma = mdp.horizon, mdp.num_states, mdp.discount
        if self._layered_maps is None:
            N = self.num_deviations
            dev_of_pair = np.full(mdp.num_pairs, -1, dtype=np.int64)
            dev_of_pair[self.nb_pair.cpu().numpy()] = np.arange(N)
            tp = dev_of_pair[mdp.trans_pair.cpu().numpy()]
            k = tp >= 0
            T_nb = sp.csr_matrix(
                (mdp.trans_prob.cpu().numpy()[k], (tp[k], mdp.trans_next.cpu().numpy()[k])),
                shape=(N, S),
            )
            t_of = self._time[self.nb_state].clamp(min=0).cpu().numpy()
            by_t = [np.flatnonzero(t_of == t) for t in range(H)]
            self._layered_maps = (
                [T_nb[i].T.tocsr() for i in by_t],
                by_t,
                self.nb_state.cpu().numpy(),
                self.nb_occ.cpu().numpy(),
                self.nb_pair.cpu().numpy(),
                self.pairs.cpu().numpy(),
                mdp.policy_sparse(self.pairs).T.tocsr(),
                sp.csr_matrix(
                    (
                        self._coef.cpu().numpy(),
                        (self._edge.cpu().numpy(), self._rep.cpu().numpy()),
                    ),
                    shape=(mdp.num_edges, N),
                ),
            )
        T_nb_t, by_t, nb_state, occ, nb, pairs, P_T, C_T = self._layered_maps
        g_np = g.detach().cpu().numpy()
        a = occ * g_np
        g_V = np.zeros((H + 1, S))  # g_V[t]: the gradient in V^t
        for t, (Tt, idx) in enumerate(zip(T_nb_t, by_t, strict=True)):
            if len(idx):
                g_V[t + 1] += gamma * (Tt @ a[idx])
                g_V[t] -= np.bincount(nb_state[idx], weights=a[idx], minlength=S)
        g_pi, g_B = np.zeros(S), np.zeros(S)
        for k in range(H, 0, -1):  # B_k = V^{H-k}
            g_B = g_B + g_V[H - k]
            g_pi += g_B
            g_B = gamma * (P_T @ g_B)
        g_r = np.zeros(mdp.num_pairs)
        g_r[nb] = a  # distinct deviation pairs
        g_r[pairs] += g_pi  # one pair per state
        return torch.from_numpy(g_r), torch.from_numpy(C_T @ g_np)

    def _scores_adjoint_cpu(self, g: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`_scores_adjoint` of the one-state set on the CPU, by :meth:`_cpu_maps`:
        ``(dz/dR)^T g = nb_occ g`` at the deviation pairs plus ``M^T K^T g`` at the policy's
        pairs, ``(dz/dw)^T g = C^T g``."""
        return self._cpu_maps().adjoint(g.detach().numpy())


@dataclass(frozen=True)
class _CpuMaps:
    """The one-state deviation scores as scipy maps (see :meth:`PolicyNeighbourhood._cpu_maps`)."""

    occ: np.ndarray  # (N,) Sherman-Morrison corrected occupancy of each deviation
    nb: np.ndarray  # (N,) deviation pairs (distinct)
    pairs: np.ndarray  # (S,) the policy's pairs (one per state)
    K: sp.csr_matrix  # (N, S)
    C: sp.csr_matrix  # (N, E)
    M: np.ndarray | None  # dense (I - gamma P_pi)^-1, or None with ``lu``
    lu: spla.SuperLU | None
    num_pairs: int

    def scores(self, r: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Deviation scores (N,) for rewards (P,) and edge weights (E,)."""
        r_pi = r[self.pairs]
        V = self.M @ r_pi if self.M is not None else self.lu.solve(r_pi)  # type: ignore[union-attr]
        return cast(np.ndarray, self.occ * r[self.nb] + self.K @ V + self.C @ w)

    def adjoint(self, g: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """``((dz/dR)^T g, (dz/dw)^T g)`` as float64 CPU tensors."""
        g_v = self.K.T @ g
        g_pi = self.M.T @ g_v if self.M is not None else self.lu.solve(g_v, trans="T")  # type: ignore[union-attr]
        g_r = np.zeros(self.num_pairs)
        g_r[self.nb] = self.occ * g  # distinct deviation pairs
        g_r[self.pairs] += g_pi  # distinct: one pair per state
        return torch.from_numpy(g_r), torch.from_numpy(self.C.T @ g)


class _AdjointLogProb(torch.autograd.Function):
    """``log P(pi) = -logsumexp(0, z(R, w))`` whose backward is the closed-form adjoint of the
    deviation scores (see :meth:`PolicyNeighbourhood.log_prob`). ``forward_fn(R, w)`` returns
    ``(log P, softmax(0, z)[1:])``; ``adjoint(p)`` returns ``((dz/dR)^T p, (dz/dw)^T p)``."""

    @staticmethod
    def forward(
        ctx: Any,
        reward: torch.Tensor,
        edge_weights: torch.Tensor,
        forward_fn: Callable[[torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]],
        adjoint: Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]],
    ) -> torch.Tensor:
        value, p = forward_fn(reward.detach(), edge_weights.detach())
        ctx.adjoint = adjoint
        ctx.save_for_backward(p)
        return value

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, None, None]:
        (p,) = ctx.saved_tensors
        g_r, g_w = ctx.adjoint(p)
        return -grad * g_r, -grad * g_w, None, None


def policy_log_prob(
    mdp: StructuredMDP,
    policy: ArrayLike,
    reward_weights: ArrayLike,
    edge_weights: ArrayLike,
    policy_set: PolicySet = "one_state",
    **kwargs: Any,
) -> float:
    """Exact ``log P(policy)`` of Eq. 3 for linear kernels.

    Args:
        mdp: the structured MDP.
        policy: (S,) integer actions.
        reward_weights: primal ``theta`` (K,): ``R(s, a) = theta . phi(s, a)``.
        edge_weights: primal ``lambda`` (L,): edge ``e`` earns ``lambda . psi(e)`` when its ends
            agree.
        policy_set: the set Z sums over: ``"all"`` (every policy, enumerated and factorised over
            the components of Algorithm 1), ``"one_state"`` (the policy and its one-state
            deviations) or ``"sampled"``.
        **kwargs: passed to :class:`PolicyNeighbourhood`.

    Returns:
        ``log P(policy)`` as a float.

    Example:
        >>> import numpy as np, salnet
        >>> T = np.full((2, 2, 2), 0.5)
        >>> phi = np.eye(2)[None].repeat(2, 0)              # phi[s, a] = e_a
        >>> mdp = salnet.StructuredMDP(T, phi, [[0, 1]], [0.5, 0.5], 0.9)
        >>> round(salnet.policy_log_prob(mdp, [0, 0], [0.0, 0.0], [0.0], "all"), 4)  # uniform
        -1.3863
    """
    theta = _as_weights("reward_weights", reward_weights, mdp.num_features, mdp.device)
    lam = _as_weights("edge_weights", edge_weights, mdp.num_edge_features, mdp.device)
    reward = mdp.features @ theta
    w = mdp.edge_features @ lam
    if policy_set == "all" and kwargs.get("states") is None:
        unknown = set(kwargs) - {"states", "max_policies", "factorise"}
        if unknown:
            raise ValueError(
                f"policy_log_prob: unknown options {sorted(unknown)} for policy_set='all'"
            )
        pairs = mdp.policy_pairs(policy)
        score = _Explicit.build(mdp, pairs[None]).scores(reward, w)[0]
        log_z = log_partition_all(
            mdp,
            reward,
            w,
            factorise=kwargs.get("factorise", True),
            max_policies=kwargs.get("max_policies", 2**16),
        )
        out = float(score - log_z)
    else:
        out = float(PolicyNeighbourhood(mdp, policy, policy_set, **kwargs)(reward, w))
    if not math.isfinite(out):
        raise ValueError(
            f"policy_log_prob: log P = {out} overflowed; reward_weights {theta.tolist()} and "
            f"edge_weights {lam.tolist()} are too large for float64 scores"
        )
    return out


def _as_weights(name: str, value: ArrayLike, size: int, device: torch.device) -> torch.Tensor:
    t = torch.as_tensor(
        np.asarray(value, dtype=np.float64) if not isinstance(value, torch.Tensor) else value
    )
    t = t.to(device, torch.float64).reshape(-1) if t.dim() == 0 else t.to(device, torch.float64)
    if t.shape != (size,):
        raise ValueError(f"{name}: expected shape ({size},), got {tuple(t.shape)}")
    if not bool(torch.isfinite(t).all()):
        raise ValueError(f"{name}: contains NaN or inf: {t.tolist()}")
    return t
