"""salnet: Structured Apprenticeship Learning (Boularias, Kroemer & Peters, 2012) in PyTorch.

Example:
    >>> import numpy as np, salnet
    >>> T = np.full((2, 2, 2), 0.5)                    # T[s, a, s']
    >>> phi = np.eye(2)[None].repeat(2, 0)            # phi[s, a, k] = [a == k]
    >>> mdp = salnet.StructuredMDP(T, phi, [[0, 1]], [0.5, 0.5], 0.9)
    >>> lp = salnet.policy_log_prob(mdp, [1, 1], [0.0, 1.0], [0.5], policy_set="one_state")
    >>> round(lp, 3)
    -0.008
    >>> model = salnet.learn(mdp, salnet.Demonstration.full(mdp, [1, 1]), method="mce_irl")
    >>> sorted(salnet.LEARNERS) == sorted(["sal", "maxent", "amn", "logreg", "mce_irl"])
    True
    >>> model = salnet.learn(mdp, salnet.Demonstration.full(mdp, [1, 1]),
    ...                      prior=salnet.PriorOptions(l2=0.1), max_iter=50)
    >>> model.result.converged
    True
"""

from salnet.api import PlannerInTheLoop, learn, learn_with
from salnet.evaluation import exact_expected_return, simulate
from salnet.learning import (
    LEARNERS,
    LearnedModel,
    LearnOptions,
    ModelOptions,
    NeighbourhoodOptions,
    OptimizerOptions,
    PriorOptions,
    learn_mce_irl,
)
from salnet.model import (
    KERNELS,
    Demonstration,
    KernelEdgeWeights,
    KernelReward,
    LinearEdgeWeights,
    LinearReward,
    PolicyNeighbourhood,
    StructuredMDP,
    log_partition_all,
    policy_log_prob,
    solve,
    weakly_connected_components,
)
from salnet.planning import alpha_expansion, make_planner, plan_with_model

__all__ = [
    "KERNELS",
    "LEARNERS",
    "Demonstration",
    "KernelEdgeWeights",
    "KernelReward",
    "LearnOptions",
    "LearnedModel",
    "LinearEdgeWeights",
    "LinearReward",
    "ModelOptions",
    "NeighbourhoodOptions",
    "OptimizerOptions",
    "PlannerInTheLoop",
    "PolicyNeighbourhood",
    "PriorOptions",
    "StructuredMDP",
    "alpha_expansion",
    "exact_expected_return",
    "learn",
    "learn_mce_irl",
    "learn_with",
    "log_partition_all",
    "make_planner",
    "plan_with_model",
    "policy_log_prob",
    "simulate",
    "solve",
    "weakly_connected_components",
]
