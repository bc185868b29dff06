"""Policy evaluation by Monte Carlo rollouts and by exact forward propagation.

The paper (Boularias, Kroemer & Peters 2012, section 4.1, Fig. 2 e-f) reports the average true
reward of learned policies over ``10^5`` trials of length 50 with ``gamma = 1``. A trial starts in
``s_0 ~ start`` and plays ``a_t = policy[t, s_t]`` for ``t = 0..H-1`` (a stationary (S,) policy is
repeated), with ``s_{t+1} ~ T(s_t, a_t, .)``; its return is ``sum_{t<H} gamma^t R(s_t, a_t)``.

:func:`simulate` runs N trials at once in torch. Sampling uses inverse CDFs: the start state from
the cumulative start distribution, the next state from the flattened keys
``key[i] = trans_pair[i] + cumprob[i]`` (the within-pair cumulative probability shifted by the
pair index), so one ``torch.searchsorted`` over all transitions serves every pair: pair ``p`` with
uniform ``u`` picks the first transition with ``key > p + u``.

Common random numbers: the uniforms form one (N, H + 1) array, row i for trial i (whatever N),
column 0 for the start state and column ``t + 1`` for the transition taken at step ``t``. Two
policies evaluated with generators seeded alike therefore share their start states and the
uniforms behind every transition, which makes differences between policies far less noisy. On
the CPU the rollout runs in numpy (at the speed of a plain vectorised numpy inverse-CDF rollout):
the torch generator supplies one 62-bit seed of a numpy PCG64 stream that fills the array row by
row; on other devices it runs in torch with ``torch.rand`` on the generator's device. Both map a
uniform to a next state the same way.

:func:`exact_expected_return` propagates the state distribution ``d_{t+1} = P_{pi_t}^T d_t``
sparsely and returns ``sum_t gamma^t d_t . r_{pi_t}`` exactly.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from salnet.checks import check_discount, check_positive_int
from salnet.model.mdp import StructuredMDP

logger = logging.getLogger(__name__)

__all__ = ["RolloutResult", "exact_expected_return", "simulate"]

_DIST_ATOL = 1e-6
# Largest number of next states per pair for the padded inverse-CDF table.
_DENSE_DEGREE = 32


@dataclass(frozen=True)
class RolloutResult:
    """Monte Carlo estimate of a policy's expected return.

    Attributes:
        mean: average return over the trials.
        stderr: standard error of ``mean`` (sample std with ``ddof=1`` over ``sqrt(N)``;
            0 for a single trial).
        returns: (N,) float64 return of each trial.
        start_states: (N,) int64 start state of each trial.
    """

    mean: float
    stderr: float
    returns: torch.Tensor
    start_states: torch.Tensor


def _policy_pairs(
    mdp: StructuredMDP, policy: Any, horizon: int | None, device: torch.device
) -> torch.Tensor:
    """(H, S) pair indices of a (H, S) or stationary (S,) policy of actions."""
    pol = torch.as_tensor(policy if isinstance(policy, torch.Tensor) else np.asarray(policy))
    S = mdp.num_states
    if pol.dim() == 1:
        if pol.shape[0] != S:
            raise ValueError(f"policy: expected shape (H, {S}) or ({S},), got {tuple(pol.shape)}")
        H = mdp.horizon if horizon is None else horizon
        if H is None:
            raise ValueError(
                "horizon: a stationary (S,) policy on an MDP without a horizon needs horizon=H"
            )
        pol = pol.expand(int(H), S)
    elif pol.dim() == 2:
        if pol.shape[1] != S:
            raise ValueError(f"policy: expected shape (H, {S}) or ({S},), got {tuple(pol.shape)}")
        if horizon is not None and horizon != pol.shape[0]:
            raise ValueError(
                f"horizon: got horizon={horizon} but the policy has {pol.shape[0]} time steps"
            )
    else:
        raise ValueError(f"policy: expected shape (H, {S}) or ({S},), got {tuple(pol.shape)}")
    H = pol.shape[0]
    if isinstance(H, bool) or H < 1:
        raise ValueError(f"horizon: expected an integer >= 1, got {H!r}")
    states = torch.arange(S).expand(H, S).reshape(-1)
    pairs = mdp.to("cpu").pair_index(states, pol.reshape(-1).cpu(), name="policy")
    return pairs.reshape(H, S).to(device)


def _vector(name: str, value: Any, n: int, device: torch.device) -> torch.Tensor:
    v = torch.as_tensor(
        value.detach() if isinstance(value, torch.Tensor) else np.asarray(value, dtype=np.float64)
    ).to(device=device, dtype=torch.float64)
    if v.shape != (n,):
        raise ValueError(f"{name}: expected shape ({n},), got {tuple(v.shape)}")
    if not bool(torch.isfinite(v).all()):
        i = int((~torch.isfinite(v)).nonzero()[0, 0])
        raise ValueError(f"{name}: entry {i} is {float(v[i])}; all entries must be finite")
    return v


def _start_distribution(mdp: StructuredMDP, start: Any, device: torch.device) -> torch.Tensor:
    if start is None:
        mu0 = mdp.initial.to(device=device, dtype=torch.float64)
        return mu0 / mu0.sum()
    d = _vector("start", start, mdp.num_states, device)
    if bool((d < 0).any()):
        s = int((d < 0).nonzero()[0, 0])
        raise ValueError(f"start: negative probability {float(d[s])} at state {s}")
    if abs(float(d.sum()) - 1.0) > _DIST_ATOL:
        raise ValueError(
            f"start: expected a distribution summing to 1, got sum {float(d.sum()):.6g}"
        )
    return d


def simulate(
    mdp: StructuredMDP,
    policy: torch.Tensor | np.ndarray,
    reward_true: torch.Tensor | np.ndarray,
    *,
    num_trials: int,
    generator: torch.Generator,
    start: torch.Tensor | np.ndarray | None = None,
    horizon: int | None = None,
    discount: float = 1.0,
    device: str | torch.device | None = None,
) -> RolloutResult:
    """Monte Carlo estimate of ``E[sum_{t<H} gamma^t R(s_t, a_t)]`` from N vectorised trials.

    Args:
        mdp: the MDP whose transitions are simulated.
        policy: (H, S) actions, ``policy[t, s]`` played at time t; or a stationary (S,) policy,
            repeated for ``horizon`` steps (default ``mdp.horizon``).
        reward_true: (P,) per-pair reward scored along the trajectories (an (S, A) table or
            an (S,) state reward is converted by :meth:`StructuredMDP.pair_vector`).
        num_trials: N >= 1.
        generator: source of all randomness: N x (H + 1) uniforms in a fixed layout (common
            random numbers across policies; on the CPU from a numpy stream seeded by one draw
            of this generator, see the module docstring).
        start: (S,) start distribution; default ``mdp.initial`` normalised.
        horizon: H for a stationary policy; must match ``policy.shape[0]`` if given with a
            (H, S) policy.
        discount: ``gamma`` in [0, 1] of the return (default 1, as in the paper's evaluation).
        device: where to simulate; default the generator's device, which must match it.

    Returns:
        :class:`RolloutResult` with the mean, its standard error and the (N,) returns.

    Raises:
        ValueError: on malformed shapes, invalid actions, a non-distribution ``start``, a bad
            ``num_trials`` / ``discount``, or a device that differs from the generator's.
        TypeError: if ``generator`` is not a ``torch.Generator``.
    """
    if not isinstance(generator, torch.Generator):
        raise TypeError(f"generator: expected a torch.Generator, got {type(generator).__name__}")
    dev = torch.device(generator.device if device is None else device)
    if dev.type != torch.device(generator.device).type:
        raise ValueError(f"device: {dev} differs from the generator's device {generator.device}")
    N = check_positive_int("num_trials", num_trials)
    gamma = check_discount("discount", discount, allow_one=True)
    pairs = _policy_pairs(mdp, policy, horizon, dev)  # (H, S)
    H = pairs.shape[0]
    r = mdp.pair_vector(reward_true, name="reward_true").to(dev)  # validated (P,) float64
    mu0 = _start_distribution(mdp, start, dev)

    # inverse-CDF tables
    start_cdf = torch.cumsum(mu0, 0)
    start_cdf[int(mu0.nonzero().max()) :] = 1.0
    if dev.type == "cpu":
        returns, start_states = _simulate_numpy(mdp, pairs, r, start_cdf, N, gamma, generator)
    else:
        returns, start_states = _simulate_torch(mdp, pairs, r, start_cdf, N, gamma, generator)
    mean = float(returns.mean())
    stderr = float(returns.std(correction=1)) / math.sqrt(N) if N > 1 else 0.0
    logger.debug("simulate: N=%d H=%d mean %.6g +- %.3g", N, H, mean, stderr)
    return RolloutResult(mean=mean, stderr=stderr, returns=returns, start_states=start_states)


def _simulate_torch(
    mdp: StructuredMDP,
    pairs: torch.Tensor,
    r: torch.Tensor,
    start_cdf: torch.Tensor,
    N: int,
    gamma: float,
    generator: torch.Generator,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The rollout in torch (any device): uniforms from ``torch.rand`` on the generator."""
    dev = pairs.device
    H = pairs.shape[0]
    sampler = _TransitionSampler(mdp, dev)
    u = torch.rand(N, H + 1, generator=generator, device=dev, dtype=torch.float64)
    u = u.T.contiguous()  # (H + 1, N): same draws, one contiguous row per step
    s = torch.searchsorted(start_cdf, u[0], right=True).clamp_(max=mdp.num_states - 1)
    start_states = s
    returns = torch.zeros(N, dtype=torch.float64, device=dev)
    for t in range(H):
        p = torch.index_select(pairs[t], 0, s)
        returns.add_(torch.index_select(r, 0, p), alpha=gamma**t)
        if t + 1 < H:
            s = sampler(p, u[t + 1])
    return returns, start_states


# Trials simulated together by the numpy rollout (at most ``_CHUNK_ENTRIES // (H + 1)`` of them,
# at least 1024, for long horizons): large enough that numpy's per-call cost is amortised.
_CHUNK = 1 << 15
_CHUNK_ENTRIES = 1 << 21
# Buckets per unit interval of the bucketed inverse CDF (a power of two: ``u * _BUCKETS`` and
# ``c * _BUCKETS`` are exact, so comparisons of the scaled values are those of the unscaled).
_BUCKETS = 256
# Largest bucket table (entries) the numpy rollout builds; larger MDPs use the comparisons.
_BUCKET_ENTRIES = 1 << 24
# Cache-sized blocks of trials for the (n, H + 1) -> (H + 1, n) transpose of the bucket indices.
_TRANSPOSE_BLOCK = 1024


def _simulate_numpy(
    mdp: StructuredMDP,
    pairs: torch.Tensor,
    r: torch.Tensor,
    start_cdf: torch.Tensor,
    N: int,
    gamma: float,
    generator: torch.Generator,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The rollout in numpy (CPU), the same inverse-CDF sampling as :class:`_TransitionSampler`.

    Uniforms: a 62-bit seed drawn from the torch ``generator`` seeds a numpy PCG64 stream read
    row by row as an (N, H + 1) array -- trial i always uses row i, whatever N (common random
    numbers) -- in chunks of at most ``_CHUNK`` trials. With at most ``_DENSE_DEGREE`` next
    states per pair the next state comes from :meth:`_NumpySampler.bucketed` (one table gather
    per trial, the exact comparisons only where a threshold falls inside the uniform's bucket);
    otherwise, or where the bucket table (``P _BUCKETS`` entries) would exceed
    ``_BUCKET_ENTRIES`` or the rollout's ``N (H - 1)`` draws, from :meth:`_NumpySampler.sample`.
    Both give the first transition whose cumulative probability exceeds the uniform: the same
    draws.
    """
    H, S = pairs.shape
    seed = int(torch.randint(0, 2**62, (1,), generator=generator))
    rng = np.random.default_rng(seed)
    pairs_np = pairs.numpy()
    r_np = r.numpy()
    cdf = start_cdf.numpy()
    table = _NumpySampler(mdp)
    rewards = [r_np[pairs_np[t]] * (gamma**t) for t in range(H)]
    returns = np.zeros(N)
    start_states = np.empty(N, dtype=np.int64)
    chunk = min(N, _CHUNK, max(1024, _CHUNK_ENTRIES // (H + 1)))
    # the bucket table (P B entries) only where it is small next to the rollout's own work
    bucketed = table.dense and mdp.num_pairs * _BUCKETS <= min(N * (H - 1), _BUCKET_ENTRIES)
    if not bucketed:
        steps = [table.step(pairs_np[t]) for t in range(H)]
        for lo in range(0, N, chunk):
            hi = min(N, lo + chunk)
            u = np.ascontiguousarray(rng.random((hi - lo, H + 1)).T)  # (H + 1, n)
            s = np.minimum(np.searchsorted(cdf, u[0], side="right"), S - 1)
            start_states[lo:hi] = s
            ret = returns[lo:hi]
            for t in range(H):
                ret += np.take(rewards[t], s)
                if t + 1 < H:
                    s = table.sample(steps[t], s, u[t + 1])
        return torch.from_numpy(returns), torch.from_numpy(start_states)
    B = _BUCKETS
    pair_base = [pairs_np[t] * B for t in range(H)]  # pair * B: row of the bucket table
    raw_buf = np.empty((chunk, H + 1))
    scaled_buf = np.empty((chunk, H + 1), dtype=np.int32)
    buckets_buf = np.empty((H + 1, chunk), dtype=np.int32)
    gathered_buf = np.empty(chunk)
    key_buf = np.empty(chunk, dtype=np.int64)
    state_buf = np.empty(chunk, dtype=np.int64)
    flag_buf = np.empty(chunk, dtype=bool)
    for lo in range(0, N, chunk):
        hi = min(N, lo + chunk)
        n = hi - lo
        raw = rng.random((n, H + 1), out=raw_buf[:n])  # row i: trial lo + i
        s = state_buf[:n]
        np.minimum(np.searchsorted(cdf, raw[:, 0], side="right"), S - 1, out=s)
        start_states[lo:hi] = s
        np.multiply(raw, B, out=raw)  # exact: B is a power of two
        scaled = scaled_buf[:n]
        np.copyto(scaled, raw, casting="unsafe")  # floor(u * B), the bucket
        buckets = buckets_buf[:, :n]
        for b in range(0, n, _TRANSPOSE_BLOCK):
            buckets[:, b : b + _TRANSPOSE_BLOCK] = scaled[b : b + _TRANSPOSE_BLOCK].T
        ret = returns[lo:hi]
        gathered, key, flag = gathered_buf[:n], key_buf[:n], flag_buf[:n]
        for t in range(H):
            np.take(rewards[t], s, out=gathered, mode="clip")
            ret += gathered
            if t + 1 < H:
                np.take(pair_base[t], s, out=key, mode="clip")
                key += buckets[t + 1]
                table.bucketed(key, raw[:, t + 1], s, flag)
    return torch.from_numpy(returns), torch.from_numpy(start_states)


class _NumpySampler:
    """Numpy inverse-CDF sampling, identical draw for draw to :class:`_TransitionSampler`.

    With ``K`` the largest number of next states of a pair and ``c[p, k]`` the within-pair
    cumulative probabilities (last one exactly 1, padded with 2), the next state of pair p for
    uniform u is transition ``start[p] + #{k < K - 1: c[p, k] <= u}`` -- the first transition
    whose cumulative probability exceeds u. Pairs of more than ``_DENSE_DEGREE`` next states use
    one ``searchsorted`` over the flattened keys ``pair + cumprob`` instead.

    Bucketed form (dense case, :meth:`bucketed`): with ``B = _BUCKETS`` and the bucket
    ``b = floor(u B)``, i.e. ``b / B <= u < (b + 1) / B``, a threshold ``c <= b / B`` counts for
    every u of the bucket and one ``c >= (b + 1) / B`` for none; only a threshold strictly inside
    the bucket needs the comparison. ``bucket_next[p B + b]`` is the next state when no threshold
    of p lies strictly inside bucket b, else -1 (then the comparisons run, for those trials
    only). ``u B`` and ``c B`` are exact (B is a power of two), so the test is exact.
    """

    def __init__(self, mdp: StructuredMDP) -> None:
        tp = mdp.trans_pair.cpu().numpy()
        prob = mdp.trans_prob.cpu().numpy().astype(np.float64)
        nxt = mdp.trans_next.cpu().numpy()
        P = mdp.num_pairs
        counts = np.bincount(tp, minlength=P)
        ptr = np.concatenate([[0], np.cumsum(counts)])
        csum = np.cumsum(prob)
        before = np.concatenate([[0.0], csum])[ptr[:-1]]
        within = csum - before[tp]
        within[ptr[1:] - 1] = 1.0
        self.K = int(counts.max())
        self.dense = self.K <= _DENSE_DEGREE
        if self.dense:
            rank = np.arange(len(tp)) - ptr[tp]
            thresholds = np.full((self.K, P), 2.0)
            thresholds[rank, tp] = within
            self.thresholds = thresholds[: self.K - 1]  # the last column never counts (>= 1)
            table = np.repeat(nxt[ptr[1:] - 1][:, None], self.K, axis=1)  # pad: last next
            table[tp, rank] = nxt
            self.next = table
        else:
            self.keys = tp + within
            self.next_flat = nxt
            self.last = ptr[1:] - 1

    def _bucket_table(self) -> None:
        """``bucket_next`` (P B,) and the scaled thresholds ``c B`` for :meth:`bucketed`."""
        B = _BUCKETS
        P = self.next.shape[0]
        scaled = self.thresholds * B  # exact
        # c <= b / B  <=>  b >= ceil(c B): count, per (p, b), the thresholds at or below b / B
        first = np.minimum(np.ceil(scaled), B).astype(np.int64)
        rows = np.broadcast_to(np.arange(P), scaled.shape)
        marks = np.bincount((rows * (B + 1) + first).ravel(), minlength=P * (B + 1))
        below = np.cumsum(marks.reshape(P, B + 1)[:, :B], axis=1)
        bucket_next = self.next[np.arange(P)[:, None], below]
        inside = (np.floor(scaled) != scaled) & (scaled < B)  # strictly inside bucket floor(cB)
        bucket_next[rows[inside], np.floor(scaled[inside]).astype(np.int64)] = -1
        self.bucket_next = bucket_next.ravel()
        self.scaled_thresholds = scaled
        self.next_flat_dense = self.next.ravel()

    def bucketed(
        self, key: np.ndarray, scaled_u: np.ndarray, out: np.ndarray, flag: np.ndarray
    ) -> None:
        """Next states into ``out`` (n,) from ``key = pair * B + floor(u B)`` (n,) and the scaled
        uniforms ``u B`` (n,); ``flag`` (n,) bool is scratch. Same draws as :meth:`sample`
        (dense case only; the table is built on the first call)."""
        if not hasattr(self, "bucket_next"):
            self._bucket_table()
        np.take(self.bucket_next, key, out=out, mode="clip")
        np.less(out, 0, out=flag)
        idx = np.flatnonzero(flag)
        if idx.size:
            p = key[idx] // _BUCKETS
            uu = scaled_u[idx]
            k = p * self.K
            for row in self.scaled_thresholds:
                k += row[p] <= uu
            out[idx] = self.next_flat_dense[k]

    def step(self, pair_of_state: np.ndarray) -> tuple[np.ndarray, np.ndarray] | np.ndarray:
        """Per-state tables of one time step: the pairs (S,) the policy plays."""
        if self.dense:
            return (
                np.ascontiguousarray(self.thresholds[:, pair_of_state]),
                self.next[pair_of_state].ravel(),
            )
        return pair_of_state

    def sample(
        self, tables: tuple[np.ndarray, np.ndarray] | np.ndarray, s: np.ndarray, u: np.ndarray
    ) -> np.ndarray:
        """Next states (n,) from states ``s`` (n,) and uniforms ``u`` (n,) in [0, 1)."""
        if self.dense:
            thresholds, nxt = tables
            k = s * self.K
            for row in thresholds:
                k += np.take(row, s) <= u
            return np.take(nxt, k)
        p = tables[s]
        k = np.minimum(np.searchsorted(self.keys, p + u, side="right"), self.last[p])
        return self.next_flat[k]


class _TransitionSampler:
    """Inverse-CDF sampling of ``s' ~ T(p, .)``: the first transition of pair ``p`` (in the MDP's
    sorted ``trans_next`` order) whose within-pair cumulative probability exceeds ``u``.

    Pairs with at most ``_DENSE_DEGREE`` next states use a padded (P, K) table of cumulative
    probabilities (one gather and K comparisons per trial); otherwise one ``torch.searchsorted``
    over the flattened keys ``pair + cumprob``. Each pair's last cumulative probability is set to
    exactly 1, so ``u < 1`` always lands inside the pair.
    """

    def __init__(self, mdp: StructuredMDP, device: torch.device) -> None:
        tp = mdp.trans_pair.to(device)
        prob = mdp.trans_prob.to(device, torch.float64)
        P = mdp.num_pairs
        counts = torch.bincount(tp, minlength=P)
        ptr = torch.zeros(P + 1, dtype=torch.long, device=device)
        ptr[1:] = torch.cumsum(counts, 0)
        csum = torch.cumsum(prob, 0)
        before = torch.cat([csum.new_zeros(1), csum])[ptr[:-1]]  # mass before each pair
        within = csum - before[tp]
        within[ptr[1:] - 1] = 1.0
        self.next = mdp.trans_next.to(device)
        self.start = ptr[:-1]
        self.last = ptr[1:] - 1
        self.degree = int(counts.max())
        if self.degree <= _DENSE_DEGREE:
            rank = torch.arange(len(tp), device=device) - self.start[tp]
            table = torch.full((P, self.degree), 2.0, dtype=torch.float64, device=device)
            table[tp, rank] = within
            self.table: torch.Tensor | None = table
        else:
            self.table = None
            self.keys = tp.to(torch.float64) + within

    def __call__(self, p: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """Next states (N,) of pairs ``p`` (N,) for uniforms ``u`` (N,) in [0, 1)."""
        if self.table is not None:
            rows = torch.index_select(self.table, 0, p)
            k = torch.index_select(self.start, 0, p) + (rows <= u[:, None]).sum(1)
        else:
            k = torch.searchsorted(self.keys, p.to(torch.float64) + u, right=True)
            k = torch.minimum(k, torch.index_select(self.last, 0, p))
        return torch.index_select(self.next, 0, k)


def exact_expected_return(
    mdp: StructuredMDP,
    policy: torch.Tensor | np.ndarray,
    reward_true: torch.Tensor | np.ndarray,
    start: torch.Tensor | np.ndarray | None = None,
    discount: float = 1.0,
    *,
    horizon: int | None = None,
) -> float:
    """Exact ``E[sum_{t<H} gamma^t R(s_t, a_t)]`` by forward propagation of the state distribution.

    ``d_0 = start``, ``J = sum_t gamma^t sum_s d_t(s) R(s, pi_t(s))``,
    ``d_{t+1}(s') = sum_s d_t(s) T(s, pi_t(s), s')`` (sparse, O(H nnz(T))).

    Args:
        mdp, policy, reward_true, start, discount, horizon: as in :func:`simulate`.

    Returns:
        The expected return.

    Raises:
        ValueError: as in :func:`simulate`.
    """
    dev = mdp.device
    gamma = check_discount("discount", discount, allow_one=True)
    pairs = _policy_pairs(mdp, policy, horizon, dev)
    r = mdp.pair_vector(reward_true, name="reward_true").to(dev)  # validated (P,) float64
    d = _start_distribution(mdp, start, dev)
    prob = mdp.trans_prob.to(torch.float64)
    total = 0.0
    for t in range(pairs.shape[0]):
        total += gamma**t * float((d * r[pairs[t]]).sum())
        mass = torch.zeros(mdp.num_pairs, dtype=torch.float64, device=dev)
        mass[pairs[t]] = d
        d = torch.zeros_like(d).index_add_(0, mdp.trans_next, mass[mdp.trans_pair] * prob)
    return total
