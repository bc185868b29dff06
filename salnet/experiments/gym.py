"""The Gymnasium environment plug-in: ``python train.py env=gym env.id=FrozenLake-v1``.

Any discrete Gymnasium environment with a tabular model ``env.unwrapped.P`` (FrozenLake,
CliffWalking, Taxi, ...) becomes a structured MDP through :func:`salnet.envs.gym.from_gymnasium`,
a seals tabular model (``env.id=seals/CliffWorld7x4-v0``) through
:func:`salnet.envs.gym.from_seals`
(terminal transitions lead to one absorbing state; outcome / state features; the 4-neighbour
grid graph where the environment is a grid). The expert is the optimal policy of the true
reward (:func:`salnet.solve`); it is demonstrated in full (``demonstrations=full``) or by
``episodes`` episodes recorded with ``env.step`` with epsilon-greedy noise
(``demonstrations=episodes``, reduced by :meth:`salnet.Demonstration.from_episodes`). Every
learner (``method=...``) and planner (``planner=...``) of the other envs applies. Evaluation
plans with the ``planner`` group for ``env.eval.horizon`` steps and scores the plan twice: the
exact expected return (:meth:`salnet.envs.gym.BridgedMDP.expected_return`) and the mean return
of ``env.eval.episodes`` seeded ``env.step`` episodes (:func:`salnet.envs.gym.rollout`); the
expert is scored the same way as a reference. ``results.json`` also holds ``protocol`` and
``records`` (one per method and one ``expert``, ``map`` the id with its ``make_kwargs``, noise
0), so ``python -m salnet.experiments.compare`` reads gym sweeps.

gymnasium is imported only when this env is used (the ``gym`` extra, ``pip install salnet[gym]``).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from salnet.checks import (
    check_choice,
    check_discount,
    check_finite,
    check_fixed_reward,
    check_positive_int,
)
from salnet.envs.gym import DEFAULT_DISCOUNT, DEFAULT_FEATURES, BridgedMDP
from salnet.experiments.registry import ExperimentEnv, planner_protocol, register_env
from salnet.experiments.runs import write_json
from salnet.experiments.schema import check_finite_fields
from salnet.model.start import LEARNING_STARTS
from salnet.planning.with_model import DEFAULT_PLANNER

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from salnet.envs.noise import FeatureNoise
    from salnet.experiments.schema import MethodConfig, TrainerConfig
    from salnet.learning import LearnedModel
    from salnet.model.demonstrations import Demonstration
    from salnet.planning.planners import Planner
    from salnet.planning.robust import RobustPlanner

__all__ = ["GymConfig", "GymEnv", "GymEvalConfig", "GymNoiseConfig"]


@dataclass
class GymEvalConfig:
    """Evaluation of a learned model (``env.eval``).

    Attributes:
        horizon: planning and episode length; ``None``: the environment's ``TimeLimit``
            (an environment without one needs a number).
        episodes: seeded ``env.step`` episodes per policy.
    """

    horizon: int | None = None
    episodes: int = 1000

    def __post_init__(self) -> None:
        check_positive_int("env.eval.episodes", self.episodes)


@dataclass
class GymNoiseConfig:
    """The test-time feature noise this task declares (``env.noise``), what ``planner=robust``
    validates on (:class:`salnet.envs.noise.FeatureNoise`; keys are its arguments).

    Attributes:
        kind: ``null`` (default: none declared; ``planner=robust`` is refused) or ``feature``.
        features: reward-feature indices to noise; ``null``: the outcome kind with the lowest
            true weight (terminal first on ties: the hole / cliff of toy_text).
        mode, low, high, scale, pool, per, levels: as in :class:`~salnet.envs.noise.FeatureNoise`
            (default: ``U[0, 0.2]`` added on a fraction of the states where the feature is 0).
    """

    kind: str | None = None
    features: list[int] | None = None
    mode: str = "add_uniform"
    low: float = 0.0
    high: float = 0.2
    scale: float = 0.1
    pool: str = "zero"
    per: str = "state"
    levels: list[float] = field(default_factory=lambda: [0.4, 0.6, 0.8, 1.0])


@dataclass
class GymConfig:
    """A discrete Gymnasium environment (``env=gym``).

    Attributes:
        name: ``gym``.
        id: the Gymnasium id (``FrozenLake-v1``, ``CliffWalking-v0``, ``Taxi-v3``, ...) or a
            seals tabular model (``seals/CliffWorld7x4-v0``, ``seals/Random-v0``, ...; read by
            :func:`salnet.envs.gym.from_seals`, played through ``ExposePOMDPStateWrapper``).
        make_kwargs: keywords of ``gymnasium.make`` (e.g. ``{is_slippery: false}``).
        features: ``outcome`` (distribution of the transition's (reward, terminated) kind; the
            true reward is linear in them), ``state`` (one-hot) or, for seals ids,
            ``observation`` (the model's ``observation_matrix``).
        graph: ``auto`` (grid where known), ``grid`` or ``null`` (no structure edges).
        discount: ``gamma`` of the learning MDP (default
            :data:`salnet.envs.gym.DEFAULT_DISCOUNT`, the API's).
        learning_start: the ``mu0`` learning uses (:func:`salnet.model.start.learning_start`):
            ``auto`` (default: 1 on every demonstrated state with a real choice of action),
            ``demonstrated``, ``env`` (the environment's start distribution, which makes every
            structured planner worse than the learned reward without structure; README) or a
            list of per-state masses.
        expert_discount: ``gamma`` of the optimal expert (``null``: ``discount``).
        demonstrations: ``full`` (the whole expert policy) or ``episodes`` (recorded).
        episodes: expert episodes recorded with ``env.step`` (``demonstrations=episodes``).
        epsilon: probability of a uniformly random action in the recorded episodes.
        pin_first_outcome: with ``outcome`` features, hold the weight of the first outcome kind
            (the plain step of FrozenLake / CliffWalking / Taxi) at its true reward, a
            normalisation like the gridworld's ``fixed_goal_weight`` (without one, a constant
            living reward is free and one optimal demonstration does not pin it; see the README).
        fixed_reward: explicit ``{index: value}`` weights held fixed instead of the pin above
            (empty: only the pin), e.g. ``+env.fixed_reward.2=1.0``.
        noise: the declared test-time feature noise (``planner=robust``).
        eval: evaluation settings.
    """

    name: str = "gym"
    id: str = "FrozenLake-v1"
    make_kwargs: dict[str, Any] = field(default_factory=dict)
    features: str = DEFAULT_FEATURES
    graph: str | None = "auto"
    discount: float = DEFAULT_DISCOUNT
    learning_start: Any = "auto"
    expert_discount: float | None = None
    demonstrations: str = "full"
    episodes: int = 20
    epsilon: float = 0.0
    pin_first_outcome: bool = True
    fixed_reward: dict[str, float] = field(default_factory=dict)
    noise: GymNoiseConfig = field(default_factory=GymNoiseConfig)
    eval: GymEvalConfig = field(default_factory=GymEvalConfig)

    def __post_init__(self) -> None:
        """Checks the values (what needs the environment itself: :meth:`GymEnv.validate`).

        Raises:
            ValueError: naming the first bad setting (``env.<key>``).
        """
        check_finite_fields(self, "env.")
        check_choice("env.features", self.features, ("outcome", "state", "observation"))
        if self.graph is not None:
            check_choice("env.graph", self.graph, ("auto", "grid"))
        check_discount("env.discount", self.discount)
        if self.expert_discount is not None:
            check_discount("env.expert_discount", self.expert_discount)
        check_choice("env.demonstrations", self.demonstrations, ("full", "episodes"))
        check_positive_int("env.episodes", self.episodes)
        eps = check_finite("env.epsilon", self.epsilon)
        if not 0.0 <= eps <= 1.0:
            raise ValueError(f"env.epsilon: expected a probability in [0, 1], got {self.epsilon!r}")


class GymEnv(ExperimentEnv):
    """The Gymnasium plug-in (see the module docstring)."""

    name = "gym"
    Config = GymConfig
    # a user environment: the planner that never plans below the learned reward without
    # structure, with the MDP's own discount (the API's defaults; README "Your own environments")
    default_planner = DEFAULT_PLANNER
    planning_discount = None
    # the learned weights belong to these: the features, actions and graph of one environment
    task_keys = ("id", "make_kwargs", "features", "graph")
    module_options = True
    config: GymConfig

    # -- helpers -----------------------------------------------------------------------------
    def make(self) -> tuple[Any, BridgedMDP]:
        """``(env, task)``: the Gymnasium environment and its :class:`BridgedMDP`."""
        try:
            import gymnasium
        except ModuleNotFoundError:
            raise ValueError("env=gym needs gymnasium: pip install 'salnet[gym]'") from None
        from salnet.envs.gym import from_gymnasium

        c = self.config
        if c.id.startswith("seals/"):
            try:
                import seals  # noqa: F401 - registers the seals/ ids with gymnasium
            except ModuleNotFoundError:
                raise ValueError(f"env.id: {c.id} needs seals: pip install 'salnet[gym]'") from None
        try:
            env = gymnasium.make(c.id, **dict(c.make_kwargs))
        except gymnasium.error.Error as exc:
            raise ValueError(f"env.id: gymnasium cannot make {c.id!r} ({exc})") from None
        except (TypeError, KeyError, ValueError, IndexError) as exc:  # e.g. map_name=9x9
            raise ValueError(
                f"env.make_kwargs: {dict(c.make_kwargs)} rejected by {c.id} "
                f"({type(exc).__name__}: {exc}); see the environment's documentation for its "
                "keyword arguments and their values"
            ) from None
        if getattr(env.unwrapped, "transition_matrix", None) is not None:
            return self._seals(env)
        if c.features == "observation":
            raise ValueError(
                f"env.features: 'observation' is for seals tabular models (env.id=seals/...); "
                f"{c.id} has outcome or state features"
            )
        try:
            task = from_gymnasium(env, features=c.features, discount=c.discount, graph=c.graph)
        except TypeError as exc:
            raise ValueError(f"env.id: {c.id} is not a tabular environment ({exc})") from None
        return env, task

    def _seals(self, env: Any) -> tuple[Any, BridgedMDP]:
        """A seals tabular model (``transition_matrix``, no ``unwrapped.P``): the task by
        :func:`salnet.envs.gym.from_seals`, the environment wrapped so that its observations
        are state indices (``ExposePOMDPStateWrapper``), for recorded episodes and rollouts."""
        from seals.base_envs import ExposePOMDPStateWrapper

        from salnet.envs.gym import from_seals

        c = self.config
        try:
            task = from_seals(env, features=c.features, discount=c.discount, graph=c.graph)
        except ValueError as exc:
            raise ValueError(f"env.graph / env.features: {c.id}: {exc}") from None
        return ExposePOMDPStateWrapper(env.unwrapped), task

    def map_label(self) -> str:
        """The environment as a ``compare`` table names it: the id and its ``make_kwargs``."""
        kwargs = dict(self.config.make_kwargs)
        return " ".join([self.config.id, *(f"{k}={kwargs[k]}" for k in sorted(kwargs))])

    def _horizon(self, task: BridgedMDP) -> int:
        h = self.config.eval.horizon
        if h is None:
            if task.episode_steps is None:
                raise ValueError(
                    f"env.eval.horizon: {self.config.id} has no TimeLimit; give env.eval.horizon=H"
                )
            return int(task.episode_steps)
        return check_positive_int("env.eval.horizon", h)

    def _expert(self, task: BridgedMDP) -> np.ndarray:
        import salnet

        c = self.config
        gamma = c.discount if c.expert_discount is None else c.expert_discount
        return salnet.solve(task.mdp, task.reward, discount=gamma).policy.numpy()

    def _fixed_reward(self, task: BridgedMDP) -> dict[int, float] | None:
        c = self.config
        if c.fixed_reward:
            out = {}
            for k, v in dict(c.fixed_reward).items():
                try:
                    out[int(k)] = v
                except ValueError:
                    raise ValueError(f"env.fixed_reward: index {k!r} is not an integer") from None
            return check_fixed_reward(out, task.mdp.num_features, name="env.fixed_reward")
        return task.pinned_weights() if c.pin_first_outcome else None

    def noise_model(self, task: BridgedMDP | None = None) -> FeatureNoise | None:
        """``env.noise`` as a :class:`~salnet.envs.noise.FeatureNoise` (``None`` without a
        ``kind``)."""
        from salnet.envs.noise import FeatureNoise

        n = self.config.noise
        if n.kind is None:
            return None
        check_choice("env.noise.kind", n.kind, ("feature",))
        features = n.features
        if features is None:
            task = self.make()[1] if task is None else task
            if task.true_weights is None:
                raise ValueError("env.noise.features: give the indices (no true outcome weights)")
            w = np.asarray(task.true_weights)
            terminal = np.array(["terminal" in name for name in task.feature_names])
            features = [int(np.lexsort((~terminal, w))[0])]
        try:
            return FeatureNoise(
                features=features,
                mode=n.mode,
                low=n.low,
                high=n.high,
                scale=n.scale,
                pool=n.pool,
                per=n.per,
                levels=n.levels,
            )
        except ValueError as exc:
            raise ValueError(f"env.noise: {exc}") from None

    # -- plug-in interface -------------------------------------------------------------------
    def validate(self, *, method: str | None = None) -> None:
        """The checks that need the environment (the config's values check themselves,
        :class:`GymConfig`): the id, ``make_kwargs`` and graph build a task, the fixed reward,
        learning start, horizon and noise features fit it; and ``method``."""
        super().validate(method=method)
        _, task = self.make()  # the id, make_kwargs and graph, before any training
        self._fixed_reward(task)
        start = self._learning_start()
        if isinstance(start, str):
            check_choice("env.learning_start", start, LEARNING_STARTS)
        else:
            task.mdp.with_initial(start, name="env.learning_start")
        self._horizon(task)
        noise = self.noise_model(task)
        if noise is not None and max(noise.features) >= task.mdp.num_features:
            raise ValueError(
                f"env.noise.features: {list(noise.features)} outside the task's "
                f"{task.mdp.num_features} features {list(task.feature_names)}"
            )

    def _learning_start(self) -> str | np.ndarray:
        spec = self.config.learning_start
        if isinstance(spec, str):
            return spec
        try:
            return np.asarray(list(spec), dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(
                f"env.learning_start: expected auto, demonstrated, env or a list of per-state "
                f"masses, got {spec!r}"
            ) from None

    def demonstrations(self, env: Any, task: BridgedMDP, seed: int) -> Demonstration:
        """The expert's demonstration (``full``) or its recorded ``env.step`` episodes."""
        import salnet

        c, expert = self.config, self._expert(task)
        if c.demonstrations == "full":
            return salnet.Demonstration.full(task.mdp, expert)
        gen = np.random.default_rng(seed)
        limit = task.episode_steps or self._horizon(task)
        episodes = []
        for i in range(c.episodes):
            obs, _ = env.reset(seed=seed) if i == 0 else env.reset()
            observations, actions = [obs], []
            for _ in range(limit):
                a = (
                    int(gen.integers(env.action_space.n))
                    if gen.random() < c.epsilon
                    else int(expert[obs])
                )
                obs, _, terminated, truncated, _ = env.step(a)
                observations.append(obs)
                actions.append(a)
                if terminated or truncated:
                    break
            episodes.append((observations, actions))
        return salnet.Demonstration.from_episodes(task.mdp, episodes)

    def train(
        self,
        *,
        method: MethodConfig,
        trainer: TrainerConfig,
        planner: Planner,
        seed: int,
        out_dir: Path,
        writer: Any = None,
    ) -> tuple[LearnedModel, dict[str, Any]]:
        import salnet
        from salnet.experiments.modules import method_modules

        env, task = self.make()
        demo = self.demonstrations(env, task, seed)
        fixed = self._fixed_reward(task)
        modules = method_modules(
            method,
            reward_context={"in_features": task.mdp.num_features},
            edge_context={"in_features": task.mdp.num_edge_features},
        )
        if "reward_model" in modules and fixed is not None:
            raise ValueError(
                f"env.fixed_reward / env.pin_first_outcome pin coordinates {sorted(fixed)} of "
                "the linear reward; a reward module has none: set env.pin_first_outcome=false "
                "and leave env.fixed_reward empty"
            )
        model = salnet.learn(
            task.mdp,
            demo,
            method=method.name,
            l2=method.l2,
            policy_set=method.policy_set,
            loop_planner=method.loop_planner or None,
            fixed_reward=fixed,
            learning_start=self._learning_start(),
            **modules,
            max_iter=trainer.max_iter,
            tol_grad=trainer.tol_grad,
            tol_change=trainer.tol_change,
            check_separable=trainer.check_separable,
            seed=seed,
            writer=writer,
            progress=trainer.progress,
        )
        learned = salnet.solve(task.mdp, model.reward_of(task.mdp).detach()).policy.numpy()
        states = demo.states
        agreement = float((learned[states] == demo.policy[states]).mean())
        robust = {}
        if getattr(planner, "needs_noise_model", False):  # the choice goes to checkpoint.pt
            fitted = self._robust_for(planner, model, task, seed=seed)
            robust["robust"] = fitted.record()
            setattr(model, "robust_record", robust["robust"])  # noqa: B010 - nn.Module typing
        return model, {
            **robust,
            "method": method.name,
            "env": self.config.id,
            "objective": None if model.result is None else model.result.objective,
            "reward_weights": model.summary()["reward_weights"],
            "feature_names": list(task.feature_names),
            "demonstrated_states": len(states),
            "train_expert_agreement": agreement,
        }

    def _robust_for(
        self, planner: Planner, model: Any, task: BridgedMDP, *, seed: int
    ) -> RobustPlanner:
        """``planner=robust`` for ``model``: its stored choice (``model.robust_record``, from
        ``checkpoint.pt``) when fitted with these settings, else fitted on noised copies of the
        task (:meth:`RobustPlanner.for_model`; cached per model)."""
        key = (id(model), id(planner), int(seed))
        cache: dict[tuple[int, int, int], tuple[Any, RobustPlanner]]
        cache = self.__dict__.setdefault("_robust", {})
        if key not in cache:  # the model is kept so that its id stays unique
            fitted = cast("RobustPlanner", planner).for_model(
                model,
                task.mdp,
                self.noise_model(task),
                seed=seed,
                horizon=self._horizon(task),
                stored=getattr(model, "robust_record", None),
            )
            cache[key] = (model, fitted)
        return cache[key][1]

    def evaluate(
        self,
        models: Mapping[str, Any],
        *,
        planner: Planner,
        seed: int,
        out_dir: Path,
        writer: Any = None,
        progress: bool = True,
    ) -> dict[str, Any]:
        from salnet.envs.gym import rollout

        env, task = self.make()
        H = self._horizon(task)
        E = self.config.eval.episodes

        def score(policy: Any) -> dict[str, float]:
            stats = rollout(env, task.policy(policy), episodes=E, seed=seed, max_steps=H)
            return {
                "exact": task.expected_return(policy, horizon=H),
                "rollout_mean": stats.mean,
                "rollout_stderr": stats.stderr,
            }

        from salnet.planning import plan_with_model

        returns, plans, robust = {}, {}, {}
        for label, model in models.items():
            t0 = time.perf_counter()
            model_planner = planner
            if getattr(planner, "needs_noise_model", False):  # planner=robust: per model
                fitted = self._robust_for(planner, model, task, seed=seed)
                model_planner = fitted
                robust[label] = fitted.record()
            plan = plan_with_model(model, task.mdp, model_planner, horizon=H)
            seconds = time.perf_counter() - t0
            returns[label] = {**score(plan.policy), "plan_seconds": seconds}
            plans[label] = plan.policy[0] if plan.policy.dim() == 2 else plan.policy
        expert_policy = self._expert(task)
        expert = score(expert_policy)
        if writer is not None:  # the families every env logs: eval/*, plan/*, policy images
            for label, r in {**returns, "expert": expert}.items():
                for key in ("exact", "rollout_mean", "rollout_stderr"):
                    writer.add_scalar(f"eval/{label}/{key}", r[key], 0)
                if "plan_seconds" in r:
                    writer.add_scalar(f"plan/{label}/seconds", r["plan_seconds"], 0)
            shape = grid_shape(env)
            if shape is not None:
                for label, pol in {**plans, "expert": expert_policy}.items():
                    writer.add_figure(
                        f"eval/{label}/policy", policy_figure(pol, shape, title=label), 0
                    )
        cell = self.map_label()

        def record(method: str, r: dict[str, float]) -> dict[str, Any]:
            return {
                "method": method,
                "map": cell,
                "noise": 0.0,
                "mean": r["rollout_mean"],
                "stderr": r["rollout_stderr"],
                "exact": r["exact"],
                "num_trials": E,
                "horizon": H,  # per map (its TimeLimit): compare checks a map's jobs agree
            }

        payload = {
            "env": self.config.id,
            "horizon": H,
            "episodes": E,
            "seed": seed,
            "returns": returns,
            "expert": expert,
            # what `python -m salnet.experiments.compare` reads and checks (as the gridworld's)
            "protocol": {
                "episodes": E,
                "seed": seed,
                "planner_discount": getattr(planner, "discount", None),
                **planner_protocol(planner),
            },
            "records": [record(k, v) for k, v in returns.items()] + [record("expert", expert)],
        }
        if robust:
            payload["robust"] = robust
        write_json(Path(out_dir) / "results.json", payload)
        summary = {
            "returns": {k: v["exact"] for k, v in returns.items()},
            "expert_return": expert["exact"],
        }
        if robust:
            summary["robust_choice"] = {k: v["choice"] for k, v in robust.items()}
        return summary


def grid_shape(env: Any) -> tuple[int, int] | None:
    """``(rows, cols)`` of a grid-shaped toy-text environment (FrozenLake's ``desc``,
    CliffWalking's ``shape``), or ``None``."""
    u = getattr(env, "unwrapped", env)
    shape = getattr(u, "shape", None)
    if shape is None and getattr(u, "desc", None) is not None:
        shape = np.asarray(u.desc).shape
    n = getattr(getattr(u, "observation_space", None), "n", None)
    if shape is None or len(shape) != 2 or n != shape[0] * shape[1]:
        return None
    return int(shape[0]), int(shape[1])


def policy_figure(policy: Any, shape: tuple[int, int], *, title: str = "") -> Figure:
    """A pyplot-free figure of a grid policy (row-major states): each cell shows its action
    index in the environment's own order (FrozenLake: 0 left, 1 down, 2 right, 3 up;
    CliffWalking: 0 up, 1 right, 2 down, 3 left)."""
    from matplotlib.figure import Figure

    rows, cols = shape
    acts = np.asarray(policy.cpu() if hasattr(policy, "cpu") else policy)[: rows * cols]
    fig = Figure(figsize=(0.5 * cols + 1, 0.5 * rows + 1), layout="constrained")
    ax = fig.add_subplot()
    ax.set_xlim(-0.5, cols - 0.5)
    ax.set_ylim(rows - 0.5, -0.5)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title)
    for s, a in enumerate(acts):
        r, c = divmod(s, cols)
        ax.text(c, r, str(int(a)), ha="center", va="center", fontsize=8)
    return fig


register_env(GymEnv)
