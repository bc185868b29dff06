"""Training on noised copies of the training MDP, each paired with the expert.

Test-time feature noise (Fig. 2: a spurious "bad" feature on a fraction of the cells) is a
distribution shift the expert never shows. One remedy is to train on seeded copies of the
training MDP drawn from the evaluation's noise model, each paired with the same expert policy,
so the likelihood (Eq. 5) asks the model to explain the expert under the noise as well.

The copies and the clean MDP are put side by side as one block-diagonal
:class:`~salnet.model.mdp.StructuredMDP` (:func:`disjoint_union`: no transition or edge joins two
blocks), with one :class:`~salnet.learning.Demonstration` per block whose deviations are taken in
that block only. Since scores add over blocks and every deviation stays in its block, the
log-likelihood is exactly ``sum_k log P_k(pi^E)``, the sum of the per-copy likelihoods.

**Failure mode.** The expert is optimal on the clean MDP but not on a noised copy, so the copies
are usually *not* separable from their neighbourhoods (the maximum-likelihood weights exist), and
when the noise hides the feature the expert responds to, the best fit is to explain the expert by
nothing: the reward weights collapse towards 0 (measured on the gridworld in issue 9: theta
~0.01, every method failed). :func:`learn_noised` detects this by the range of the learned reward
on the clean MDP relative to a clean fit's, and reports and warns.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import scipy.sparse as sp
import torch

from salnet.checks import check_positive_int
from salnet.learning.learners import learn
from salnet.learning.model import LearnedModel
from salnet.model.demonstrations import Demonstration
from salnet.model.mdp import StructuredMDP

logger = logging.getLogger(__name__)

__all__ = ["disjoint_union", "learn_noised", "noised_training_set"]


def disjoint_union(mdps: Sequence[StructuredMDP]) -> tuple[StructuredMDP, list[np.ndarray]]:
    """The block-diagonal MDP of several MDPs with the same actions, features and objective.

    Returns:
        ``(union, offsets)``: the union MDP and, per input MDP, the (S_k,) state indices of its
        block in the union. ``initial`` is concatenated (total mass the sum of the masses).

    Raises:
        ValueError: for an empty list, or MDPs with different numbers of actions, features, edge
            features, discounts or horizons.
    """
    if not mdps:
        raise ValueError("mdps: expected at least one StructuredMDP")
    first = mdps[0]
    for i, m in enumerate(mdps):
        if not isinstance(m, StructuredMDP):
            raise TypeError(f"mdps[{i}]: expected a StructuredMDP, got {type(m).__name__}")
        got = (m.num_actions, m.num_features, m.num_edge_features, m.discount, m.horizon)
        want = (
            first.num_actions,
            first.num_features,
            first.num_edge_features,
            first.discount,
            first.horizon,
        )
        if got != want:
            raise ValueError(
                f"mdps[{i}]: (actions, features, edge features, discount, horizon) = {got}, "
                f"expected {want} as mdps[0]"
            )
    ps, pa, feats, rows, cols, vals, edges, psi, mu0, blocks = (
        [],
        [],
        [],
        [],
        [],
        [],
        [],
        [],
        [],
        [],
    )
    s_off = p_off = 0
    for m in mdps:
        S = m.num_states
        ps.append(m.pair_state.cpu().numpy() + s_off)
        pa.append(m.pair_action.cpu().numpy())
        feats.append(m.features.cpu().numpy())
        rows.append(m.trans_pair.cpu().numpy() + p_off)
        cols.append(m.trans_next.cpu().numpy() + s_off)
        vals.append(m.trans_prob.cpu().numpy())
        edges.append(m.edges.cpu().numpy().reshape(-1, 2) + s_off)
        psi.append(m.edge_features.cpu().numpy())
        mu0.append(m.initial.cpu().numpy())
        blocks.append(np.arange(s_off, s_off + S))
        s_off += S
        p_off += m.num_pairs
    initial = np.concatenate(mu0)
    trans = sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(p_off, s_off)
    )
    union = StructuredMDP.from_pairs(
        np.concatenate(ps),
        np.concatenate(pa),
        trans,
        np.concatenate(feats),
        np.concatenate(edges),
        initial,
        first.discount,
        np.concatenate(psi),
        num_states=s_off,
        num_actions=first.num_actions,
        horizon=first.horizon,
        initial_scale=float(initial.sum()),
    )
    return union, blocks


def noised_training_set(
    mdp: StructuredMDP,
    demonstration: Demonstration,
    make_copy: Callable[[np.random.Generator], StructuredMDP],
    *,
    copies: int = 4,
    seed: int = 0,
    include_clean: bool = True,
) -> tuple[StructuredMDP, list[Demonstration]]:
    """The clean MDP and ``copies`` noised copies side by side, each paired with the expert.

    Args:
        mdp: the training MDP; demonstration: its expert demonstration.
        make_copy: builds one noised copy of ``mdp`` (same states, actions and layout) from a
            ``numpy.random.Generator``; copy ``k`` gets ``default_rng([seed, k])``.
        copies: number of noised copies (>= 1).
        seed: seeds the copies.
        include_clean: keep the clean MDP as the first block.

    Returns:
        ``(union, demonstrations)``: the block-diagonal MDP and one demonstration per block (the
        expert's policy on every block, deviations at the demonstrated states of that block).
    """
    copies = check_positive_int("copies", copies)
    parts = [mdp] if include_clean else []
    for k in range(int(copies)):
        c = make_copy(np.random.default_rng([int(seed), k]))
        if (
            not isinstance(c, StructuredMDP)
            or c.num_states != mdp.num_states
            or not torch.equal(c.pair_action, mdp.pair_action)
        ):
            raise ValueError(
                f"make_copy: copy {k} must be a StructuredMDP with the states and actions of mdp "
                f"({mdp.num_states} states, {mdp.num_pairs} pairs)"
            )
        parts.append(c)
    union, blocks = disjoint_union(parts)
    policy = np.concatenate([demonstration.policy] * len(parts))
    demos = [Demonstration(policy, b[demonstration.states]) for b in blocks]
    return union, demos


def learn_noised(
    mdp: StructuredMDP,
    demonstration: Demonstration,
    make_copy: Callable[[np.random.Generator], StructuredMDP],
    *,
    copies: int = 4,
    seed: int = 0,
    include_clean: bool = True,
    collapse_ratio: float = 0.1,
    planner: Any = None,
    **learn_kwargs: Any,
) -> LearnedModel:
    """:func:`salnet.learning.learn` on :func:`noised_training_set`, with collapse detection.

    A clean fit (``learn(mdp, demonstration, **learn_kwargs)``) is run as the reference. The fit
    on the copies is reported as **collapsed** when the range ``max R - min R`` of its reward on
    the clean MDP is below ``collapse_ratio`` times the clean fit's. ``planner`` (a
    :class:`~salnet.learning.planned.LoopPlanner`) is passed to both fits for a planned
    ``policy_set`` (:func:`salnet.api.learn_noised` supplies the default).

    Returns:
        The :class:`~salnet.learning.LearnedModel` fitted on the copies, with ``model.noised`` a
        JSON-friendly report: ``copies``, ``separable`` (the LP on the copies' neighbourhood),
        ``reward_range``, ``clean_reward_range``, ``range_ratio``, ``collapsed`` and the clean
        fit's ``clean_reward_weights`` (where primal weights exist).
    """
    if not (isinstance(collapse_ratio, (int, float)) and 0 < collapse_ratio < 1):
        raise ValueError(f"collapse_ratio: expected a number in (0, 1), got {collapse_ratio!r}")
    union, demos = noised_training_set(
        mdp, demonstration, make_copy, copies=copies, seed=seed, include_clean=include_clean
    )
    clean = learn(mdp, demonstration, planner=planner, **learn_kwargs)
    model = learn(union, demos, planner=planner, **learn_kwargs)
    with torch.no_grad():
        r_clean = clean.reward_of(mdp)
        r_model = model.reward_of(mdp)
    clean_range = float(r_clean.max() - r_clean.min())
    model_range = float(r_model.max() - r_model.min())
    ratio = model_range / clean_range if clean_range > 0 else float("nan")
    collapsed = bool(clean_range > 0 and ratio < collapse_ratio)
    try:
        clean_theta = clean.theta.cpu().tolist()
    except (AttributeError, ValueError):
        clean_theta = None
    model.noised = {
        "copies": int(copies),
        "include_clean": bool(include_clean),
        "separable": model.separable,
        "reward_range": model_range,
        "clean_reward_range": clean_range,
        "range_ratio": ratio,
        "collapsed": collapsed,
        "clean_reward_weights": clean_theta,
    }
    if collapsed:
        logger.warning(
            "noised copies: the fit collapsed (reward range %.3g vs %.3g for the clean fit, ratio "
            "%.3g < %.3g; separable: %s): the expert is not explained under the noise model, so "
            "the likelihood prefers weights near 0; use fewer or milder copies, or the clean fit",
            model_range,
            clean_range,
            ratio,
            collapse_ratio,
            model.separable,
        )
    return model
