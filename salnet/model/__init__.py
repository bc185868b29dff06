"""The model: structured MDPs, kernel modules and the exact SAL likelihood (paper sections
2-3.5)."""

from salnet.model.demonstrations import Demonstration
from salnet.model.kernels import (
    KERNELS,
    AffineModel,
    FeatureBlockReward,
    KernelEdgeWeights,
    KernelReward,
    LinearEdgeWeights,
    LinearReward,
)
from salnet.model.likelihood import PolicyNeighbourhood, log_partition_all, policy_log_prob
from salnet.model.mdp import StructuredMDP, weakly_connected_components
from salnet.model.nets import FCNReward, MLPReward
from salnet.model.solve import Solution, solve
from salnet.model.start import LEARNING_STARTS, learning_start

__all__ = [
    "KERNELS",
    "LEARNING_STARTS",
    "AffineModel",
    "Demonstration",
    "FCNReward",
    "FeatureBlockReward",
    "KernelEdgeWeights",
    "KernelReward",
    "LinearEdgeWeights",
    "LinearReward",
    "MLPReward",
    "PolicyNeighbourhood",
    "Solution",
    "StructuredMDP",
    "learning_start",
    "log_partition_all",
    "policy_log_prob",
    "solve",
    "weakly_connected_components",
]
