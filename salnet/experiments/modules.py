"""Reward / edge modules chosen in the config (``method.reward_model._target_=...``).

The ``method`` group holds two module entries in Hydra's ``_target_`` style (no Hydra needed to
read them) and the number of restarts::

    python train.py method.reward_model._target_=salnet.model.nets.MLPReward \\
        +method.reward_model.hidden=[32] method.restarts=4 env.fixed_goal_weight=null
    python train.py method.reward_model._target_=mypkg.MyNet +method.reward_model.width=64

``_target_: null`` (the default) keeps the learner's own linear / kernel model. The target is
imported at start-up (an unimportable path fails before any work, naming the key); the env
builds the module once the training MDP exists (:func:`method_modules`), offering the
constructor ``in_features`` (K of the reward, K_e of the edge model) and env-specific values
(the gridworld: ``width``, ``num_actions``; the grasp task: ``blocks``, the ``(cols, gate)``
stage blocks of :class:`~salnet.model.nets.BlockMLPReward`) for parameters the config leaves
unset (:func:`salnet.learning.modules.learner_modules`, shared by every env). The checkpoint
stores the target, its arguments and the ``state_dict`` (:mod:`salnet.experiments.checkpoint`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, TypeGuard

from salnet.learning.modules import import_target, learner_modules

__all__ = [
    "MODULE_KEYS",
    "check_method_modules",
    "method_modules",
    "module_configured",
]

#: the module entries of the ``method`` group
MODULE_KEYS = ("reward_model", "edge_model")


def module_configured(spec: Mapping[str, Any] | None) -> TypeGuard[Mapping[str, Any]]:
    """Whether a ``method.<key>`` entry names a module (``_target_`` not null)."""
    return spec is not None and spec.get("_target_") is not None


def check_method_modules(method: Any, env: Any) -> None:
    """Start-up checks of ``method.reward_model`` / ``method.edge_model`` / ``method.restarts``.

    ``method.restarts`` itself (an integer >= 1) is checked by
    :class:`~salnet.experiments.schema.MethodConfig` when the config is built.

    Raises:
        ValueError: naming the key: an unimportable target, or an env that does not take
            modules (``env.module_options`` false).
    """
    restarts = int(getattr(method, "restarts", 1))
    configured = [k for k in MODULE_KEYS if module_configured(getattr(method, k, None))]
    if (configured or restarts > 1) and not getattr(env, "module_options", False):
        keys = [f"method.{k}" for k in configured] + (["method.restarts"] if restarts > 1 else [])
        from salnet.experiments.registry import ENVS

        takes = ", ".join(f"env={n}" for n, c in sorted(ENVS.items()) if c.module_options)
        raise ValueError(
            f"{keys}: env={env.name} builds its own reward model and does not take modules or "
            f"restarts from the config (envs that do: {takes})"
        )
    for k in configured:
        import_target(f"method.{k}", getattr(method, k)["_target_"])


def method_modules(
    method: Any,
    *,
    reward_context: Mapping[str, Any],
    edge_context: Mapping[str, Any],
) -> dict[str, Any]:
    """``learn`` keywords from the ``method`` config: the built modules and ``restarts``.

    Args:
        method: the ``method`` config (:class:`~salnet.experiments.schema.MethodConfig`).
        reward_context, edge_context: values offered to the constructors (e.g.
            ``{"in_features": K}``; see :func:`salnet.learning.modules.build_module`).

    Returns:
        ``{"reward_model": module, "edge_model": module, "restarts": k}`` with only the
        configured modules (``nn.Module`` s and an ``int``: keywords of ``learn``).
    """
    return learner_modules(
        getattr(method, "reward_model", None),
        getattr(method, "edge_model", None),
        int(getattr(method, "restarts", 1)),
        reward_context=reward_context,
        edge_context=edge_context,
    )
