"""The three-step grasping MDP of section 4.2 (Fig. 3) built from a :class:`GraspScene`.

Boularias, Kroemer & Peters (2012), section 4.2: "grasping an object can be seen as an MDP with
three steps: reaching, preshaping, and grasping ... At any step, the robot can either proceed to
the next step or restart from the beginning and get a reward of 0."

States (N candidate points, O rolls), in this index order:

* ``s0 = 0``: the initial state, occupied at t = 0; its actions are the N points (action j picks
  point j; the approach is the surface normal) and lead to point state j;
* ``point_state(i) = 1 + i``, t = 1: actions are the O rolls (action o) and, with
  ``restart=True``, ``RESTART = O``; roll o leads to point-roll state (i, o);
* ``point_roll_state(i, o) = 1 + N + i O + o``, t = 2: actions ``CLOSE = O + 1`` (close the
  fingers) and ``RESTART``;
* ``terminal = 1 + N + N O``: absorbing, one action (``RESTART``), reward 0.

Restart is modelled as a move to the absorbing zero-reward terminal. Within one episode of
horizon 3 this is exact: restarting ends the attempt with return 0 (a new attempt would be a new
episode from s0), and it keeps the MDP layered (every multi-action state is reachable at one
time step only, :meth:`StructuredMDP.layers`), so the exact one-state likelihood applies. There is
no restart at t = 0 (s0 must pick a point; a restart there would return 0 as well, which equals
picking a point and restarting at t = 1).

Rewards are linear in the kernel feature maps of one (P, K) feature matrix with column blocks
(:data:`GATE1`, :data:`EIG`, :data:`GATE2`, :data:`BITS`):

* ``R1`` (t = 1, every roll pair ``(point_state(i), o)``): gate1 = 1, eig = eigenvalue features
  of point i ("a function of the first three eigenvalues of the scatter matrix");
* ``R2`` (t = 2, close pairs ``(point_roll_state(i, o), CLOSE)``): gate2 = 1, bits = the 30
  collision bits of (i, o);
* restart pairs, s0 pairs and the terminal: all zeros ("no reward at t = 0", restart "gets a
  reward of 0").

Structure graph ("k-nearest neighbours ... Euclidean distance and k = 6 in the state space of
positions, and the angular distance with k = 2 in the discretised state space of hand
orientations"), one constant edge feature:

* point kNN: ``(point_state(i), point_state(j))`` for the symmetrised Euclidean kNN of the points
  (labels there are rolls, so neighbouring points prefer the same hand orientation);
* roll kNN: ``(point_roll_state(i, o), point_roll_state(i, o'))`` for angular kNN rolls o, o'
  (k = 2 gives the roll cycle), so neighbouring rolls of a point agree on close / restart;
* optionally (``point_roll_edges=True``) also ``(point_roll_state(i, o), point_roll_state(j, o))``
  for kNN points i, j: the product graph. Off by default: it multiplies E by about O and adds
  little, since the t = 2 choice is binary and already smoothed over rolls.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from salnet.envs.grasp.scene import GraspScene
from salnet.model.demonstrations import Demonstration
from salnet.model.graphs import angular_knn_edges, knn_edges
from salnet.model.mdp import StructuredMDP

logger = logging.getLogger(__name__)

__all__ = [
    "BITS",
    "EIG",
    "GATE1",
    "GATE2",
    "GraspMDP",
    "LabelMDP",
    "build_grasp_mdp",
    "build_label_mdp",
    "grasp_demonstrations",
    "select_demo_grasps",
]

# Feature column layout shared by the grasp MDP and the AMN / logistic-regression label MDP.
GATE1 = 0
EIG = [1, 2, 3]
GATE2 = 4
N_BITS = 30
BITS = list(range(5, 5 + N_BITS))
NUM_FEATURES = 5 + N_BITS
HORIZON = 3


def _check_scene(scene: GraspScene, k_points: int) -> tuple[int, int]:
    pts = np.asarray(scene.points)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"scene.points: expected shape (N, 3), got {pts.shape}")
    N = len(pts)
    if N == 0:
        raise ValueError("scene.points: the point cloud is empty (N = 0); nothing to grasp")
    if not np.all(np.isfinite(pts)):
        bad = int(np.argmax(~np.isfinite(pts).all(1)))
        raise ValueError(f"scene.points: point {bad} is not finite ({pts[bad].tolist()})")
    if N <= k_points:
        raise ValueError(f"scene.points: need more than k_points = {k_points} points, got N = {N}")
    eig = np.asarray(scene.eigenvalues)
    if eig.shape != (N, 3) or not np.all(np.isfinite(eig)):
        raise ValueError(
            f"scene.eigenvalues: expected finite values of shape ({N}, 3), got "
            f"{eig.shape}{'' if eig.shape != (N, 3) else ' with NaN/inf'}"
        )
    rolls = np.asarray(scene.rolls)
    O = len(rolls)
    if rolls.ndim != 1 or O < 1:
        raise ValueError(f"scene.rolls: expected a non-empty (O,) array, got {rolls.shape}")
    bits = np.asarray(scene.collision)
    if bits.shape != (N, O, N_BITS):
        raise ValueError(f"scene.collision: expected shape ({N}, {O}, {N_BITS}), got {bits.shape}")
    return N, O


def _transform(eig: np.ndarray, transform: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
    eig = np.asarray(eig, dtype=np.float64)
    if transform is None:
        return eig
    shift, scale = (np.asarray(v, dtype=np.float64).reshape(-1) for v in transform)
    if shift.shape != (3,) or scale.shape != (3,) or not np.all(scale > 0):
        raise ValueError(
            f"eig_transform: expected (shift (3,), positive scale (3,)), got "
            f"{shift.shape}, {scale.shape}"
        )
    return (eig - shift) / scale


@dataclass(frozen=True)
class GraspMDP:
    """The grasp MDP and its index maps (see the module docstring for the layout).

    Attributes:
        mdp: the layered :class:`StructuredMDP` (horizon 3, gamma 1, mu0 = 1 at s0).
        n_points: N candidate points.
        n_orient: O rolls.
        restart: whether restart actions exist at t = 1 and t = 2.
        rolls: (O,) roll angles.
    """

    mdp: StructuredMDP
    n_points: int
    n_orient: int
    restart: bool
    rolls: np.ndarray

    s0: int = 0

    @property
    def RESTART(self) -> int:
        return self.n_orient

    @property
    def CLOSE(self) -> int:
        return self.n_orient + 1

    @property
    def terminal(self) -> int:
        return 1 + self.n_points + self.n_points * self.n_orient

    @property
    def point_states(self) -> np.ndarray:
        """(N,) state of each point (t = 1)."""
        return 1 + np.arange(self.n_points)

    def point_state(self, i: int | np.ndarray) -> int | np.ndarray:
        return 1 + np.asarray(i) if isinstance(i, np.ndarray) else 1 + int(i)

    def point_roll_state(self, i: int | np.ndarray, o: int | np.ndarray) -> int | np.ndarray:
        """State of point i with roll o (t = 2)."""
        return 1 + self.n_points + np.asarray(i) * self.n_orient + np.asarray(o)

    def check_grasp(self, point: int, roll: int) -> None:
        """Raises ``ValueError`` unless ``0 <= point < N`` and ``0 <= roll < O``."""
        if not (isinstance(point, (int, np.integer)) and 0 <= point < self.n_points):
            raise ValueError(
                f"grasp: point {point!r} does not exist; the scene has points "
                f"0..{self.n_points - 1}"
            )
        if not (isinstance(roll, (int, np.integer)) and 0 <= roll < self.n_orient):
            raise ValueError(
                f"grasp: roll {roll!r} does not exist; the scene has rolls 0..{self.n_orient - 1}"
            )

    def trajectory(self, point: int, roll: int) -> np.ndarray:
        """(3, 2) (state, action) rows of the grasp: s0 -> point -> roll -> close."""
        self.check_grasp(point, roll)
        return np.array(
            [
                [self.s0, point],
                [self.point_state(point), roll],
                [int(self.point_roll_state(point, roll)), self.CLOSE],
            ],
            dtype=np.int64,
        )

    def q0(self, values: np.ndarray) -> np.ndarray:
        """(N,) ``Q^0(s0, j)`` from planned values (H + 1, S): reward 0 at t = 0 plus V^1."""
        return np.asarray(values)[1, self.point_states]

    def greedy_grasp(self, policy: np.ndarray) -> tuple[int, int] | None:
        """The (point, roll) the planned non-stationary policy (H, S) executes from s0.

        Returns ``None`` ("no grasp") if it restarts at t = 1 or t = 2.
        """
        pol = np.asarray(policy)
        j = int(pol[0, self.s0])
        o = int(pol[1, self.point_state(j)])
        if o >= self.n_orient:
            return None
        if int(pol[2, int(self.point_roll_state(j, o))]) != self.CLOSE:
            return None
        return j, o


def build_grasp_mdp(
    scene: GraspScene,
    *,
    k_points: int = 6,
    k_orient: int = 2,
    restart: bool = True,
    point_roll_edges: bool = False,
    eig_transform: tuple[np.ndarray, np.ndarray] | None = None,
) -> GraspMDP:
    """Builds the section 4.2 MDP of one scene (no dense S x A array anywhere).

    Args:
        scene: the observed object (points (N, 3), eigenvalues (N, 3), collision (N, O, 30),
            rolls (O,)).
        k_points: Euclidean kNN over points (paper: 6).
        k_orient: angular kNN over rolls (paper: 2); ignored when O < 3 (O = 2 gives one edge).
        restart: add the zero-reward restart action at t = 1 and t = 2.
        point_roll_edges: also join (i, o) and (j, o) for kNN points i, j (the product graph).
        eig_transform: optional fixed ``(shift (3,), scale (3,))``: the eig columns hold
            ``(eigenvalues - shift) / scale`` (e.g. the training cloud's mean and std, applied
            unchanged to every test cloud, so kernels see comparable magnitudes).

    Returns:
        The :class:`GraspMDP`; ``S = 2 + N + N O``, pairs ``N + N (O + r) + N O (1 + r) + 1``
        with ``r = restart``.

    Raises:
        ValueError: empty cloud, non-finite points or features, too few points for the kNN,
            inconsistent array shapes.
    """
    N, O = _check_scene(scene, k_points)
    eig = _transform(scene.eigenvalues, eig_transform)
    bits = np.asarray(scene.collision, dtype=np.float64)
    r = int(bool(restart))
    ROLL_ACTIONS = np.arange(O)
    RESTART, CLOSE = O, O + 1
    S = 2 + N + N * O
    term = S - 1
    pts_state = 1 + np.arange(N)
    pr_state = (1 + N + np.arange(N * O)).reshape(N, O)

    # t = 0: s0 -> point j
    ps0, pa0, nx0 = np.zeros(N, np.int64), np.arange(N), pts_state
    f0 = np.zeros((N, NUM_FEATURES))
    # t = 1: point i -> roll o (R1 features) | restart
    ps1 = np.repeat(pts_state, O)
    pa1 = np.tile(ROLL_ACTIONS, N)
    nx1 = pr_state.ravel()
    f1 = np.zeros((N * O, NUM_FEATURES))
    f1[:, GATE1] = 1.0
    f1[:, EIG] = np.repeat(eig, O, axis=0)
    # t = 2: point-roll (i, o) -> close (R2 features)
    ps2 = pr_state.ravel()
    pa2 = np.full(N * O, CLOSE)
    nx2 = np.full(N * O, term)
    f2 = np.zeros((N * O, NUM_FEATURES))
    f2[:, GATE2] = 1.0
    f2[:, BITS] = bits.reshape(N * O, N_BITS)
    blocks = [(ps0, pa0, nx0, f0), (ps1, pa1, nx1, f1), (ps2, pa2, nx2, f2)]
    if r:
        restart_states = np.concatenate([pts_state, pr_state.ravel()])
        n_r = len(restart_states)
        blocks.append(
            (
                restart_states,
                np.full(n_r, RESTART),
                np.full(n_r, term),
                np.zeros((n_r, NUM_FEATURES)),
            )
        )
    blocks.append(
        (np.array([term]), np.array([RESTART]), np.array([term]), np.zeros((1, NUM_FEATURES)))
    )
    pair_state = np.concatenate([b[0] for b in blocks])
    pair_action = np.concatenate([b[1] for b in blocks])
    nxt = np.concatenate([b[2] for b in blocks]).astype(np.int64)
    feats = np.concatenate([b[3] for b in blocks])

    pk = knn_edges(np.asarray(scene.points, dtype=np.float64), k_points)
    edges = [pts_state[pk]]
    if O >= 2:
        ang = np.stack([np.cos(scene.rolls), np.sin(scene.rolls)], 1)
        if isinstance(k_orient, bool) or int(k_orient) != k_orient or k_orient < 1:
            raise ValueError(
                f"k_orient: expected an integer >= 1 (neighbouring rolls), got {k_orient!r}"
            )
        rk = angular_knn_edges(ang, min(int(k_orient), O - 1))
        # roll edges (o, o') replicated at every point
        edges.append(np.stack([pr_state[:, rk[:, 0]].ravel(), pr_state[:, rk[:, 1]].ravel()], 1))
    if point_roll_edges:
        edges.append(np.stack([pr_state[pk[:, 0]].ravel(), pr_state[pk[:, 1]].ravel()], 1))
    edges_arr = np.sort(np.concatenate(edges), axis=1)
    initial = np.zeros(S)
    initial[0] = 1.0
    mdp = StructuredMDP.from_pairs(
        pair_state,
        pair_action,
        nxt,
        feats,
        edges_arr,
        initial,
        1.0,
        num_states=S,
        num_actions=max(N, O + 2),
        horizon=HORIZON,
    )
    logger.debug("grasp MDP: %r", mdp)
    return GraspMDP(
        mdp=mdp,
        n_points=N,
        n_orient=O,
        restart=bool(restart),
        rolls=np.asarray(scene.rolls, dtype=np.float64),
    )


def select_demo_grasps(
    scene: GraspScene, n: int, rng: np.random.Generator
) -> list[tuple[int, int]]:
    """Picks ``n`` successful grasps (distinct handle points, one successful roll each).

    The paper gives "six trajectories leading to a successful grasp from its handle"; here they
    are drawn from the scene's ground-truth table: ``n`` distinct points with at least one
    successful roll, uniformly without replacement, each with a uniformly drawn successful roll.

    Raises:
        ValueError: if the scene has no ground truth or fewer than ``n`` graspable points.
    """
    if scene.success is None:
        raise ValueError("select_demo_grasps: the scene has no ground-truth success table")
    good = np.flatnonzero(np.asarray(scene.success).any(1))
    if len(good) < n:
        raise ValueError(
            f"select_demo_grasps: need {n} graspable points, the scene has {len(good)}"
        )
    points = np.sort(rng.choice(good, size=n, replace=False))
    return [(int(i), int(rng.choice(np.flatnonzero(scene.success[i])))) for i in points]


def grasp_demonstrations(
    gmdp: GraspMDP,
    grasps: list[tuple[int, int]],
    *,
    completion: str = "nearest",
    close_completion: bool = True,
) -> list[Demonstration]:
    """One :class:`Demonstration` per grasp trajectory [(s0, i), (point i, o), ((i, o), close)].

    All trajectories start at s0 with different first actions, so a single deterministic policy
    cannot explain them together: each is its own demonstration, and :func:`salnet.learn` sums
    their log-likelihoods. Deviations are taken at the three demonstrated states only; the
    policy elsewhere is completed as follows:

    * point-roll states (t = 2): ``CLOSE`` when ``close_completion`` (default) — the expert closes
      the hand whenever it reaches t = 2, so a deviation "pick point j at s0" is scored with the
      grasp it would lead to, ``R1(j) + R2(j, o)``. (Without it the generic rule below leaves
      them at their first valid action, ``RESTART``, and R2 is never compared across points.)
    * point states (t = 1) and, without ``close_completion``, point-roll states: ``completion``
      (default ``"nearest"``: the action of the nearest demonstrated state in the structure graph
      by breadth-first search. The kNN graph over points is connected, so *every* point state
      plays the demonstrated roll; states no demonstrated state reaches play their first valid
      action).

    Raises:
        ValueError: if a grasp refers to a point or roll the scene does not have.
    """
    if len(grasps) == 0:
        raise ValueError("grasp_demonstrations: expected at least one (point, roll) grasp")
    out = []
    t2 = np.asarray(
        gmdp.point_roll_state(
            np.repeat(np.arange(gmdp.n_points), gmdp.n_orient),
            np.tile(np.arange(gmdp.n_orient), gmdp.n_points),
        )
    )
    for i, o in grasps:
        demo = Demonstration.from_trajectories(
            gmdp.mdp, [gmdp.trajectory(i, o)], completion=completion
        )
        if close_completion:
            policy = demo.policy.copy()
            policy[t2] = gmdp.CLOSE
            demo = Demonstration(policy, demo.states)
        out.append(demo)
    return out


@dataclass(frozen=True)
class LabelMDP:
    """Point labelling problem of the classification baselines (AMN, logistic regression).

    One state per candidate point, two actions: ``0`` restart (reward 0) and ``1`` grasp (reward
    ``R1``: gate1 = 1 and the eigenvalue features, the same column layout as :class:`GraspMDP`).
    ``mu0 = 1`` at every point, horizon 1: with gamma = 0 the likelihood (Eq. 5) is an AMN over
    the kNN graph, and without edges a logistic regression (Table 1).
    """

    mdp: StructuredMDP
    n_points: int

    GRASP: int = 1
    RESTART: int = 0


def build_label_mdp(
    scene: GraspScene,
    *,
    k_points: int = 6,
    eig_transform: tuple[np.ndarray, np.ndarray] | None = None,
) -> LabelMDP:
    """Builds the :class:`LabelMDP` of a scene (kNN edges among points, constant feature).

    ``eig_transform`` as in :func:`build_grasp_mdp`.

    Raises:
        ValueError: as :func:`build_grasp_mdp`.
    """
    N, _ = _check_scene(scene, k_points)
    pair_state = np.repeat(np.arange(N), 2)
    pair_action = np.tile([0, 1], N)
    feats = np.zeros((2 * N, NUM_FEATURES))
    feats[1::2, GATE1] = 1.0
    feats[1::2, EIG] = _transform(scene.eigenvalues, eig_transform)
    nxt = np.repeat(np.arange(N), 2)  # horizon 1: the next state is never used
    mdp = StructuredMDP.from_pairs(
        pair_state,
        pair_action,
        nxt,
        feats,
        knn_edges(np.asarray(scene.points, float), k_points),
        np.ones(N),
        1.0,
        num_states=N,
        num_actions=2,
        horizon=1,
        initial_scale=float(N),
    )
    return LabelMDP(mdp=mdp, n_points=N)
