"""Gridworld navigation with noisy reward features (Boularias, Kroemer & Peters 2012, sec. 4.1).

The protocol of section 4.1 and Fig. 2, with every choice the paper leaves open exposed as a
keyword argument:

* **Grid.** ``height x width`` cells (the paper: 10 x 25); state ``s = r * width + c``
  (row-major, row 0 at the top). Actions ``0..3`` are N, S, E, W (:data:`ACTIONS`); N is
  ``row - 1``.
* **Transitions** ``T[s, a, s']`` (:func:`transition_pairs`: sparse per pair, (S * 4, S);
  :func:`transition_matrix`: dense (S, 4, S), for small grids): with probability ``1 - slip`` the
  intended
  move, otherwise a move in one of the four directions chosen uniformly (so the intended one has
  total probability ``1 - slip + slip / 4``). The paper's "randomly moved to one of the four
  adjacent states with probability 5%" gives ``slip = 0.05``. Moves into the border leave the
  robot where it is.
* **Features** (action-independent): ``phi1 = 1`` on goal cells, ``phi2 = 1`` on bad cells, or
  a noisy value (:func:`add_noise`). True reward ``R(s, a) = phi1(s) - 20 phi2(s)`` on the
  noise-free features (``true_weights``).
* **Structure graph:** the 4-neighbour grid with one constant edge feature (section 4.1).
* **Expert:** the optimal stationary policy under the true reward, ``gamma = 0.95``, by value
  iteration; ties go to the first action in N, S, E, W order (:func:`expert_policy`).
* **Layouts** are ASCII maps (:func:`parse_map`): ``.`` free, ``#`` bad, ``G`` goal, one grid row
  per line; blank lines and lines starting with ``;`` are ignored. The shipped maps
  (:data:`SHIPPED_MAPS`, in ``salnet/envs/maps/``) follow Fig. 2: ``train`` (Fig. 2(a)) and two
  test maps (Fig. 2(b-d)), each with two large bad regions and a 2 x 2 goal (the figure shows the
  goal as a small area, "goal states" in the text).

Index conventions: ``T[s, a, s']``, ``phi[s, a, k]`` with ``k = 0`` goal and ``k = 1`` bad;
grids ``(H, W)`` arrays indexed ``[r, c]`` and flattened row-major to ``(S,)``.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal, cast

import numpy as np
import scipy.sparse as sp
import torch

from salnet.checks import check_discount
from salnet.model.graphs import grid_edges
from salnet.model.mdp import StructuredMDP

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

logger = logging.getLogger(__name__)

__all__ = [
    "ACTIONS",
    "MAPS_DIR",
    "MOVES",
    "SHIPPED_MAPS",
    "TRUE_WEIGHTS",
    "GridLayout",
    "add_noise",
    "expert_policy",
    "format_map",
    "greedy_actions",
    "load_map",
    "load_shipped_map",
    "make_gridworld_mdp",
    "optimal_q",
    "parse_map",
    "policy_arrows_figure",
    "random_layout",
    "state_features",
    "state_reward",
    "transition_matrix",
    "transition_pairs",
    "true_reward",
]

ACTIONS: tuple[str, ...] = ("N", "S", "E", "W")
#: (d_row, d_col) of each action, in :data:`ACTIONS` order.
MOVES = np.array([[-1, 0], [1, 0], [0, 1], [0, -1]], dtype=np.int64)
MAPS_DIR = Path(__file__).resolve().parent / "maps"
SHIPPED_MAPS: tuple[str, ...] = ("train", "test1", "test2")
TRUE_WEIGHTS: tuple[float, float] = (1.0, -20.0)

_FREE, _BAD, _GOAL, _COMMENT = ".", "#", "G", ";"
_MAP_CHARS = (_FREE, _BAD, _GOAL)


# ---------------------------------------------------------------------------- layouts
@dataclass(frozen=True, eq=False)
class GridLayout:
    """A gridworld layout: which cells are bad and which are goals.

    Attributes:
        bad: (H, W) bool, ``True`` on bad cells (``phi2 = 1``).
        goal: (H, W) bool, ``True`` on goal cells (``phi1 = 1``); at least one, none bad.
        name: where the layout came from (a file path, ``"<string>"``, ``"random"``).

    Raises:
        ValueError: if the masks are not 2-D bool arrays of one shape, there is no goal cell or a
            cell is both bad and a goal.
    """

    bad: np.ndarray
    goal: np.ndarray
    name: str = field(default="<layout>")

    def __post_init__(self) -> None:
        bad, goal = np.asarray(self.bad), np.asarray(self.goal)
        if bad.dtype != bool or goal.dtype != bool:
            raise ValueError(
                f"GridLayout: bad and goal must be bool, got {bad.dtype}, {goal.dtype}"
            )
        if bad.ndim != 2 or bad.shape != goal.shape or bad.size == 0:
            raise ValueError(
                f"GridLayout: bad and goal must be non-empty (H, W) arrays of one shape, got "
                f"{bad.shape} and {goal.shape}"
            )
        if not goal.any():
            raise ValueError(f"GridLayout {self.name}: no goal cell")
        both = np.argwhere(bad & goal)
        if len(both):
            r, c = both[0]
            raise ValueError(f"GridLayout {self.name}: cell ({r}, {c}) is both bad and a goal")
        bad, goal = bad.copy(), goal.copy()
        bad.flags.writeable = goal.flags.writeable = False
        object.__setattr__(self, "bad", bad)
        object.__setattr__(self, "goal", goal)

    @property
    def shape(self) -> tuple[int, int]:
        return self.bad.shape

    @property
    def height(self) -> int:
        return self.bad.shape[0]

    @property
    def width(self) -> int:
        return self.bad.shape[1]

    @property
    def num_states(self) -> int:
        return self.bad.size

    @property
    def phi1(self) -> np.ndarray:
        """(H, W) float goal feature."""
        return self.goal.astype(np.float64)

    @property
    def phi2(self) -> np.ndarray:
        """(H, W) float noise-free bad-region feature."""
        return self.bad.astype(np.float64)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, GridLayout):
            return NotImplemented
        return bool(np.array_equal(self.bad, other.bad) and np.array_equal(self.goal, other.goal))

    def __repr__(self) -> str:
        return (
            f"GridLayout({self.name!r}, {self.height}x{self.width}, bad={int(self.bad.sum())}, "
            f"goal={int(self.goal.sum())})"
        )


def parse_map(text: str, name: str = "<string>") -> GridLayout:
    """Parses an ASCII map: ``.`` free, ``#`` bad, ``G`` goal, one grid row per line.

    Blank lines and lines whose first non-blank character is ``;`` are ignored; trailing
    whitespace is stripped (any other whitespace is an unknown character).

    Args:
        text: the map.
        name: shown in error messages (the file path for :func:`load_map`).

    Returns:
        The layout, ``bad`` and ``goal`` of shape (rows, columns).

    Raises:
        ValueError: ``"<name>:<line>:<col>: ..."`` for an unknown character or a row whose length
            differs from the first row's; ``"<name>: ..."`` for a map without rows or without a
            goal cell.
    """
    rows: list[str] = []
    first_line = 0
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.rstrip()
        if not line or line.lstrip().startswith(_COMMENT):
            continue
        for col, ch in enumerate(line, start=1):
            if ch not in _MAP_CHARS:
                raise ValueError(
                    f"{name}:{lineno}:{col}: unknown character {ch!r}; expected one of "
                    f"{', '.join(repr(c) for c in _MAP_CHARS)} (free, bad, goal) or a ';' comment"
                )
        if not rows:
            first_line = lineno
        elif len(line) != len(rows[0]):
            col = min(len(line), len(rows[0])) + 1
            found = repr(line[col - 1]) if len(line) > len(rows[0]) else "end of line"
            raise ValueError(
                f"{name}:{lineno}:{col}: ragged rows: this row has {len(line)} cells, expected "
                f"{len(rows[0])} like the first row (line {first_line}); found {found}"
            )
        rows.append(line)
    if not rows:
        raise ValueError(
            f"{name}: empty map (no grid rows; blank lines and ';' comments are ignored); "
            f"expected rows of {', '.join(repr(c) for c in _MAP_CHARS)}"
        )
    grid = np.array([list(r) for r in rows])
    goal = grid == _GOAL
    if not goal.any():
        raise ValueError(
            f"{name}: no goal cell {_GOAL!r} in the {grid.shape[0]}x{grid.shape[1]} map; "
            f"expected at least one"
        )
    return GridLayout(bad=grid == _BAD, goal=goal, name=name)


def load_map(path: str | Path) -> GridLayout:
    """Reads an ASCII map file (format: :func:`parse_map`).

    Raises:
        FileNotFoundError: if ``path`` does not exist (the message names it).
        ValueError: as :func:`parse_map`, naming the file.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"gridworld map file not found: {str(p)!r}")
    return parse_map(p.read_text(encoding="utf-8"), name=str(p))


def load_shipped_map(name: str) -> GridLayout:
    """Loads one of :data:`SHIPPED_MAPS` (``"train"``, ``"test1"``, ``"test2"``)."""
    if name not in SHIPPED_MAPS:
        raise ValueError(f"load_shipped_map: unknown map {name!r}; expected one of {SHIPPED_MAPS}")
    return load_map(MAPS_DIR / f"{name}.txt")


def format_map(layout: GridLayout) -> str:
    """The ASCII map of ``layout``; ``parse_map(format_map(x)) == x``."""
    grid = np.full(layout.shape, _FREE)
    grid[layout.bad] = _BAD
    grid[layout.goal] = _GOAL
    return "".join("".join(row) + "\n" for row in grid)


def _dilate(mask: np.ndarray, radius: int) -> np.ndarray:
    """Cells within Chebyshev distance ``radius`` of ``mask``."""
    out = mask.copy()
    H, W = mask.shape
    for dr in range(-radius, radius + 1):
        for dc in range(-radius, radius + 1):
            src = mask[max(0, -dr) : H - max(0, dr), max(0, -dc) : W - max(0, dc)]
            out[max(0, dr) : H - max(0, -dr), max(0, dc) : W - max(0, -dc)] |= src
    return out


def _rect_region(
    shape: tuple[int, int], area: int, forbidden: np.ndarray, rng: np.random.Generator
) -> np.ndarray | None:
    H, W = shape
    h = int(rng.integers(max(1, -(-area // W)), min(H, area) + 1))
    w = max(1, min(W, round(area / h)))
    r0, c0 = int(rng.integers(0, H - h + 1)), int(rng.integers(0, W - w + 1))
    region = np.zeros(shape, dtype=bool)
    region[r0 : r0 + h, c0 : c0 + w] = True
    return None if (region & forbidden).any() else region


def _blob_region(
    shape: tuple[int, int], area: int, forbidden: np.ndarray, rng: np.random.Generator
) -> np.ndarray | None:
    H, W = shape
    allowed = np.flatnonzero(~forbidden.ravel())
    if len(allowed) < area:
        return None
    region = np.zeros(H * W, dtype=bool)
    region[rng.choice(allowed)] = True
    flat_forbidden = forbidden.ravel()
    for _ in range(area - 1):
        cells = np.flatnonzero(region)
        r, c = np.divmod(cells, W)
        nr, nc = r[:, None] + MOVES[:, 0], c[:, None] + MOVES[:, 1]
        ok = (nr >= 0) & (nr < H) & (nc >= 0) & (nc < W)
        frontier = np.unique((nr * W + nc)[ok])
        frontier = frontier[~region[frontier] & ~flat_forbidden[frontier]]
        if not len(frontier):
            return None
        region[rng.choice(frontier)] = True
    return region.reshape(shape)


def random_layout(
    height: int,
    width: int,
    rng: np.random.Generator,
    n_regions: int = 2,
    *,
    region_fraction: float | tuple[float, float] = (0.08, 0.16),
    shape: Literal["rect", "blob"] = "rect",
    region_gap: int = 1,
    goal_size: int = 1,
    goal_margin: int = 1,
    max_tries: int = 1000,
) -> GridLayout:
    """A random layout with ``n_regions`` large bad regions and a goal on free cells.

    Each region covers about ``region_fraction`` of the grid (a float, or a range sampled
    uniformly per region): an axis-aligned rectangle (``shape="rect"``) or a 4-connected blob grown
    from a random seed cell (``"blob"``). Regions stay ``region_gap`` cells (Chebyshev distance)
    apart, so they are distinct connected components when ``region_gap >= 1``. The goal is a
    ``goal_size x goal_size`` square of free cells at least ``goal_margin + 1`` cells (Chebyshev)
    from every bad cell. Rejection sampling, ``max_tries`` attempts per placement.

    Args:
        height, width: grid size.
        rng: the only source of randomness.
        n_regions: number of bad regions (>= 0).

    Returns:
        The layout, named ``"random"``.

    Raises:
        ValueError: for invalid sizes or fractions, or if no placement was found in ``max_tries``
            attempts (the regions or goal do not fit).
    """
    if height < 1 or width < 1 or n_regions < 0 or goal_size < 1:
        raise ValueError(
            f"random_layout: expected height, width, goal_size >= 1 and n_regions >= 0, got "
            f"{height}x{width}, goal_size={goal_size}, n_regions={n_regions}"
        )
    pair = (region_fraction, region_fraction) if np.isscalar(region_fraction) else region_fraction
    lo, hi = cast("tuple[float, float]", pair)  # np.isscalar does not narrow the union
    if not 0 < lo <= hi <= 1:
        raise ValueError(f"random_layout: expected 0 < region_fraction <= 1, got {region_fraction}")
    if shape not in ("rect", "blob"):
        raise ValueError(f"random_layout: shape must be 'rect' or 'blob', got {shape!r}")
    grow = _rect_region if shape == "rect" else _blob_region
    dims = (height, width)
    bad = np.zeros(dims, dtype=bool)
    for k in range(n_regions):
        forbidden = _dilate(bad, region_gap) if bad.any() else bad.copy()
        for _ in range(max_tries):
            area = max(1, round(rng.uniform(lo, hi) * height * width))
            region = grow(dims, area, forbidden, rng)
            if region is not None:
                bad |= region
                break
        else:
            raise ValueError(
                f"random_layout: could not place bad region {k + 1} of {n_regions} in "
                f"{max_tries} tries ({height}x{width}, region_fraction={region_fraction})"
            )
    near_bad = _dilate(bad, goal_margin) if bad.any() else bad
    # top-left corners (r, c) whose goal_size square avoids near_bad
    g = goal_size
    if g > height or g > width:
        raise ValueError(f"random_layout: goal_size {g} does not fit a {height}x{width} grid")
    ok = np.ones((height - g + 1, width - g + 1), dtype=bool)
    for dr in range(g):
        for dc in range(g):
            ok &= ~near_bad[dr : dr + height - g + 1, dc : dc + width - g + 1]
    corners = np.argwhere(ok)
    if not len(corners):
        raise ValueError(
            f"random_layout: no free {g}x{g} goal square at distance > {goal_margin} from the bad "
            f"regions; lower region_fraction, goal_size or goal_margin"
        )
    r, c = corners[rng.integers(len(corners))]
    goal = np.zeros(dims, dtype=bool)
    goal[r : r + g, c : c + g] = True
    return GridLayout(bad=bad, goal=goal, name="random")


# ---------------------------------------------------------------------------- dynamics, reward
def _grid_successors(name: str, height: int, width: int, slip: float) -> np.ndarray:
    """(S, 4) neighbour of each state in each direction (clipped at the border), validated."""
    if height < 1 or width < 1:
        raise ValueError(f"{name}: expected a positive size, got {height}x{width}")
    if not 0.0 <= slip <= 1.0:
        raise ValueError(f"{name}: slip must lie in [0, 1], got {slip}")
    r, c = np.divmod(np.arange(height * width), width)
    nr = np.clip(r[:, None] + MOVES[:, 0], 0, height - 1)
    nc = np.clip(c[:, None] + MOVES[:, 1], 0, width - 1)
    return nr * width + nc


def transition_matrix(height: int, width: int, *, slip: float = 0.05) -> np.ndarray:
    """Dense slippery-grid transitions ``T[s, a, s']``, shape (S, 4, S), ``S = height * width``.

    ``T[s, a] = (1 - slip) e_{next(s, a)} + (slip / 4) sum_d e_{next(s, d)}`` where
    ``next(s, d)`` is the neighbour in direction d, clipped at the border (the robot stays).

    Raises:
        ValueError: for a non-positive size or ``slip`` outside [0, 1].
    """
    nxt = _grid_successors("transition_matrix", height, width, slip)
    S, A = nxt.shape
    s_idx, a_idx = np.arange(S)[:, None, None], np.arange(A)[None, :, None]
    T = np.zeros((S, A, S))
    np.add.at(T, (s_idx[..., 0], a_idx[..., 0], nxt), 1.0 - slip)
    np.add.at(T, (s_idx, a_idx, nxt[:, None, :]), slip / A)
    return T


def transition_pairs(height: int, width: int, *, slip: float = 0.05) -> sp.csr_matrix:
    """The same slippery-grid transitions per state-action pair, sparse: (S * 4, S).

    Row ``s * 4 + a`` is ``T[s, a, :]`` of :func:`transition_matrix` (at most five non-zeros),
    built from the pairs directly, so nothing of size ``S x 4 x S`` is formed (300 x 300: 1.8e6
    stored entries instead of 3.2e10). This is what :func:`make_gridworld_mdp` and
    :func:`expert_policy` use.

    Raises:
        ValueError: for a non-positive size or ``slip`` outside [0, 1].
    """
    nxt = _grid_successors("transition_pairs", height, width, slip)
    S, A = nxt.shape
    pair = np.arange(S * A).reshape(S, A)
    rows = np.concatenate([pair.ravel(), np.repeat(pair.ravel(), A)])
    cols = np.concatenate([nxt.ravel(), np.repeat(nxt, A, axis=0).ravel()])
    vals = np.concatenate([np.full(S * A, 1.0 - slip), np.full(S * A * A, slip / A)])
    T = sp.csr_matrix((vals, (rows, cols)), shape=(S * A, S))  # duplicates are summed
    T.eliminate_zeros()
    return T


def _layout_phi2(layout: GridLayout, phi2: np.ndarray | None) -> np.ndarray:
    if phi2 is None:
        return layout.phi2
    arr = np.asarray(phi2, dtype=np.float64)
    if arr.shape != layout.shape:
        raise ValueError(f"phi2: expected shape {layout.shape} (the layout's), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("phi2: contains NaN or inf")
    return arr


def state_features(layout: GridLayout, *, phi2: np.ndarray | None = None) -> np.ndarray:
    """State features (S, 2): column 0 ``phi1`` (goal), column 1 ``phi2`` (bad, or ``phi2``)."""
    return np.stack([layout.phi1.ravel(), _layout_phi2(layout, phi2).ravel()], axis=1)


def _check_weights(true_weights: Sequence[float]) -> np.ndarray:
    w = np.asarray(true_weights, dtype=np.float64)
    if w.shape != (2,):
        raise ValueError(f"true_weights: expected two weights (goal, bad), got shape {w.shape}")
    return w


def state_reward(layout: GridLayout, *, true_weights: Sequence[float] = TRUE_WEIGHTS) -> np.ndarray:
    """Noise-free true reward per state (S,): ``w1 phi1(s) + w2 phi2(s)`` (paper: 1, -20)."""
    return state_features(layout) @ _check_weights(true_weights)


def optimal_q(
    transitions: np.ndarray,
    reward: np.ndarray,
    discount: float,
    *,
    tol: float = 1e-12,
    max_iter: int = 100_000,
) -> np.ndarray:
    """Optimal ``Q[s, a]`` of a discounted MDP by value iteration.

    ``Q_{k+1}(s, a) = R(s) + gamma sum_s' T[s, a, s'] max_a' Q_k(s', a')`` from ``Q_0 = 0``, until
    ``max |Q_{k+1} - Q_k| <= tol * max(1, max |Q_{k+1}|)``.

    Args:
        transitions: ``T[s, a, s']``, (S, A, S), or a scipy sparse (S * A, S) matrix with row
            ``s * A + a`` the distribution ``T[s, a, :]`` (:func:`transition_pairs`); then ``A``
            is taken from ``reward`` (S, A) or defaults to the four grid actions.
        reward: (S,) state reward, or (S, A).
        discount: ``gamma`` in [0, 1).

    Returns:
        (S, A) float64.

    Raises:
        ValueError: for bad shapes or ``gamma``; RuntimeError if not converged in ``max_iter``.
    """
    R = np.asarray(reward, dtype=np.float64)
    if sp.issparse(transitions):
        T2 = sp.csr_matrix(transitions, dtype=np.float64)
        S = T2.shape[1]
        A = R.shape[1] if R.ndim == 2 else len(ACTIONS)
        if T2.shape != (S * A, S):
            raise ValueError(
                f"optimal_q: sparse transitions must have shape (S * A, S) = ({S * A}, {S}), got "
                f"{T2.shape}"
            )
    else:
        T = np.asarray(transitions, dtype=np.float64)
        if T.ndim != 3 or T.shape[2] != T.shape[0]:
            raise ValueError(f"optimal_q: transitions must have shape (S, A, S), got {T.shape}")
        S, A, _ = T.shape
        T2 = T.reshape(S * A, S)
    if R.shape == (S,):
        R = np.repeat(R[:, None], A, axis=1)
    if R.shape != (S, A):
        raise ValueError(f"optimal_q: reward must have shape ({S},) or ({S}, {A}), got {R.shape}")
    discount = check_discount("optimal_q: discount", discount)
    Q = np.zeros((S, A))
    for it in range(1, max_iter + 1):
        Q_new = R + discount * (T2 @ Q.max(axis=1)).reshape(S, A)
        delta = np.abs(Q_new - Q).max()
        Q = Q_new
        if delta <= tol * max(1.0, np.abs(Q).max()):
            logger.debug("optimal_q: converged in %d iterations (delta %.3g)", it, delta)
            return Q
    raise RuntimeError(f"optimal_q: no convergence in {max_iter} iterations (delta {delta:.3g})")


def greedy_actions(q: np.ndarray, *, tie_rtol: float = 1e-9) -> np.ndarray:
    """``argmax_a Q[s, a]`` per state, ties to the lowest action index (N, S, E, W order).

    An action ties with the best if ``Q[s, a] >= max_a Q[s] - tie_rtol * max(1, |max_a Q[s]|)``.

    Returns:
        (S,) int64.
    """
    q = np.asarray(q, dtype=np.float64)
    if q.ndim != 2:
        raise ValueError(f"greedy_actions: expected Q of shape (S, A), got {q.shape}")
    best = q.max(axis=1, keepdims=True)
    tied = q >= best - tie_rtol * np.maximum(1.0, np.abs(best))
    return np.argmax(tied, axis=1).astype(np.int64)


def expert_policy(
    layout: GridLayout,
    *,
    discount: float = 0.95,
    slip: float = 0.05,
    true_weights: Sequence[float] = TRUE_WEIGHTS,
    tol: float = 1e-12,
    tie_rtol: float = 1e-9,
) -> np.ndarray:
    """The demonstration: the optimal stationary policy under the noise-free true reward.

    Value iteration (:func:`optimal_q`) on the sparse per-pair transitions
    (:func:`transition_pairs`, the same numbers as :func:`transition_matrix`) with
    ``R(s, a) = R(s)`` (:func:`state_reward`), then :func:`greedy_actions` (ties to N, then S, E,
    W).

    Returns:
        (S,) int64 action per state (row-major).
    """
    T = transition_pairs(layout.height, layout.width, slip=slip)
    q = optimal_q(T, state_reward(layout, true_weights=true_weights), discount, tol=tol)
    return greedy_actions(q, tie_rtol=tie_rtol)


# ---------------------------------------------------------------------------- test-time noise
def add_noise(
    features: GridLayout | np.ndarray,
    fraction: float,
    rng: np.random.Generator,
    *,
    amplitude: float = 0.2,
    mode: Literal["uniform", "additive"] = "uniform",
    pool: Literal["free", "all"] = "free",
) -> np.ndarray:
    """Noisy bad-region feature ``phi2`` (H, W) of section 4.1 / Fig. 2(b-d).

    Exactly ``round(fraction * |pool|)`` cells (Python's ``round``: half to even) are drawn
    without replacement from the pool, ``"free"``: every non-bad cell (goal cells included), or
    ``"all"``: every cell. Their value becomes ``U[0, amplitude]`` (``mode="uniform"``, the
    paper's "altered to values uniformly sampled from [0, 0.2]") or ``phi2 + U[0, amplitude]``
    (``"additive"``; may exceed 1 on bad cells). Other cells keep their value.

    Args:
        features: a layout, or a (H, W) ``phi2`` array whose bad cells are those with
            ``phi2 >= 1``.
        fraction: ``p`` in [0, 1].
        rng: source of randomness.

    Returns:
        A new (H, W) float64 array.

    Raises:
        ValueError: for a bad ``fraction``, ``amplitude``, ``mode``, ``pool`` or array shape.
    """
    if isinstance(features, GridLayout):
        phi2 = features.phi2
    else:
        phi2 = np.array(features, dtype=np.float64)
        if phi2.ndim != 2:
            raise ValueError(f"add_noise: expected phi2 of shape (H, W), got {phi2.shape}")
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"add_noise: fraction must lie in [0, 1], got {fraction}")
    if not (np.isfinite(amplitude) and amplitude >= 0):
        raise ValueError(f"add_noise: amplitude must be finite and >= 0, got {amplitude}")
    if mode not in ("uniform", "additive"):
        raise ValueError(f"add_noise: mode must be 'uniform' or 'additive', got {mode!r}")
    if pool == "free":
        candidates = np.flatnonzero(phi2.ravel() < 1.0)
    elif pool == "all":
        candidates = np.arange(phi2.size)
    else:
        raise ValueError(f"add_noise: pool must be 'free' or 'all', got {pool!r}")
    n = round(fraction * len(candidates))
    cells = rng.choice(candidates, size=n, replace=False)
    noise = rng.uniform(0.0, amplitude, size=n)
    out = phi2.ravel().copy()
    out[cells] = noise if mode == "uniform" else out[cells] + noise
    return out.reshape(phi2.shape)


# ---------------------------------------------------------------------------- structured MDP
def make_gridworld_mdp(
    layout: GridLayout,
    *,
    phi2: np.ndarray | None = None,
    discount: float = 0.95,
    slip: float = 0.05,
    initial_scale: Literal["states"] | float = "states",
    start: Literal["uniform", "free"] = "uniform",
    horizon: int | None = None,
) -> StructuredMDP:
    """The structured MDP of section 4.1 over ``layout``.

    Features ``phi[s, a] = (phi1(s), phi2(s))`` for every action, ``phi2`` the noisy override if
    given; the structure graph is the 4-neighbour grid (:func:`salnet.model.graphs.grid_edges`)
    with one constant edge feature; transitions :func:`transition_pairs` (the numbers of
    :func:`transition_matrix`, built per pair through
    :meth:`~salnet.model.mdp.StructuredMDP.from_pairs`, never ``S x 4 x S``).

    Args:
        layout: the grid.
        phi2: (H, W) noisy bad feature (e.g. from :func:`add_noise`); default the layout's.
        discount: ``gamma``.
        slip: see :func:`transition_matrix`.
        initial_scale: ``"states"``: ``mu0 = 1`` on each start state (the paper's convention;
            total mass ``S`` for ``start="uniform"``), or a float total mass spread uniformly.
        start: start states: ``"uniform"`` every state, ``"free"`` the non-bad cells.
        horizon: ``None`` (discounted) or a finite horizon ``H``.

    Returns:
        A :class:`~salnet.model.mdp.StructuredMDP` with S = H * W states, 4 actions, K = 2.
    """
    S = layout.num_states
    feats = state_features(layout, phi2=phi2)
    if start == "uniform":
        starts = np.ones(S, dtype=bool)
    elif start == "free":
        starts = ~layout.bad.ravel()
        if not starts.any():
            raise ValueError("make_gridworld_mdp: start='free' but every cell is bad")
    else:
        raise ValueError(f"make_gridworld_mdp: start must be 'uniform' or 'free', got {start!r}")
    n_start = int(starts.sum())
    if isinstance(initial_scale, str):
        if initial_scale != "states":
            raise ValueError(
                f"make_gridworld_mdp: initial_scale must be 'states' or a positive number, got "
                f"{initial_scale!r}"
            )
        mass = float(n_start)
    else:
        mass = float(initial_scale)
    initial = starts * (mass / n_start)
    A = len(ACTIONS)
    return StructuredMDP.from_pairs(
        np.repeat(np.arange(S), A),
        np.tile(np.arange(A), S),
        transition_pairs(layout.height, layout.width, slip=slip),
        np.repeat(feats, A, axis=0),
        grid_edges(layout.height, layout.width),
        initial,
        discount,
        num_states=S,
        num_actions=A,
        horizon=horizon,
        initial_scale=mass,
    )


def true_reward(
    layout: GridLayout, mdp: StructuredMDP, *, true_weights: Sequence[float] = TRUE_WEIGHTS
) -> torch.Tensor:
    """Noise-free true reward of every pair of ``mdp`` (P,), ``R(p) = R(state(p))``."""
    if mdp.num_states != layout.num_states:
        raise ValueError(
            f"true_reward: mdp has {mdp.num_states} states, layout {layout.shape} has "
            f"{layout.num_states}"
        )
    r = torch.as_tensor(state_reward(layout, true_weights=true_weights), dtype=torch.float64)
    return r.to(mdp.device)[mdp.pair_state]


# ---------------------------------------------------------------------------- figures
def policy_arrows_figure(
    features: GridLayout | np.ndarray,
    policy: np.ndarray | torch.Tensor | Sequence[int],
    *,
    ax: Axes | None = None,
    title: str | None = None,
    goal: np.ndarray | None = None,
    cmap: str = "jet",
) -> Figure:
    """Fig. 2-style plot: ``phi2`` as colour (blue low, red high) and one arrow per cell.

    Builds a standalone :class:`matplotlib.figure.Figure` (no pyplot, so no GUI backend) unless
    ``ax`` is given.

    Args:
        features: a layout (its noise-free ``phi2``, goal cells marked) or a (H, W) ``phi2``.
        policy: (S,) actions in 0..3 (N, S, E, W), row-major.
        ax: draw into these axes instead of a new figure.
        title: axes title.
        goal: (H, W) bool goal cells to outline (default: the layout's; none for an array).
        cmap: colour map, range [0, 1].

    Returns:
        The figure holding the axes.
    """
    if isinstance(features, GridLayout):
        phi2 = features.phi2
        goal = features.goal if goal is None else goal
    else:
        phi2 = np.asarray(features, dtype=np.float64)
        if phi2.ndim != 2:
            raise ValueError(f"policy_arrows_figure: expected phi2 (H, W), got {phi2.shape}")
    H, W = phi2.shape
    pol = np.asarray(policy.cpu() if isinstance(policy, torch.Tensor) else policy)
    if pol.shape != (H * W,) or pol.dtype.kind not in "iu":
        raise ValueError(
            f"policy_arrows_figure: expected an integer policy of shape ({H * W},), got "
            f"{pol.dtype} {pol.shape}"
        )
    if pol.size and (pol.min() < 0 or pol.max() >= len(ACTIONS)):
        raise ValueError(f"policy_arrows_figure: actions must lie in [0, {len(ACTIONS)})")
    if ax is None:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(max(4.0, 0.4 * W), max(2.0, 0.4 * H)), layout="constrained")
        ax = fig.add_subplot()
    else:
        # the axes' figure (a SubFigure for axes placed in one; colorbar and the caller's use
        # are the same)
        fig = cast("Figure", ax.figure)
    im = ax.imshow(phi2, cmap=cmap, vmin=0.0, vmax=1.0, origin="upper", interpolation="nearest")
    fig.colorbar(im, ax=ax, label=r"$\phi_2$", shrink=0.8)
    rows, cols = np.divmod(np.arange(H * W), W)
    # screen directions (angles="uv" ignores the inverted y axis of imshow): N is up
    u = np.array([0.0, 0.0, 1.0, -1.0])[pol]
    v = np.array([1.0, -1.0, 0.0, 0.0])[pol]
    ax.quiver(
        cols,
        rows,
        u,
        v,
        angles="uv",
        pivot="middle",
        scale=1 / 0.7,  # arrows 0.7 cells long
        scale_units="xy",
        color="white",
        edgecolor="black",
        linewidth=0.3,
        width=0.1 / max(W, 1),
    )
    if goal is not None:
        g = np.asarray(goal, dtype=bool)
        if g.shape != (H, W):
            raise ValueError(f"policy_arrows_figure: goal must have shape {(H, W)}, got {g.shape}")
        from matplotlib.patches import Rectangle

        for r, c in np.argwhere(g):
            ax.add_patch(
                Rectangle((c - 0.5, r - 0.5), 1, 1, fill=False, edgecolor="yellow", linewidth=2.0)
            )
    ax.set_xticks([])
    ax.set_yticks([])
    if title is not None:
        ax.set_title(title)
    return fig
