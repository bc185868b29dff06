"""Learning: demonstrations, the L-BFGS learner and the Table 1 methods (paper section 3.5)."""

from salnet.learning.demonstrations import Demonstration
from salnet.learning.lbfgs import FitResult, fit, separating_direction
from salnet.learning.mce_irl import learn_mce_irl, mce_occupancy, soft_value_iteration
from salnet.learning.modules import build_module
from salnet.learning.options import LEARNERS, OptimizerOptions, PriorOptions
from salnet.learning.sal import METHODS, LearnedModel, learn, with_discount

__all__ = [
    "LEARNERS",
    "METHODS",
    "Demonstration",
    "FitResult",
    "LearnedModel",
    "OptimizerOptions",
    "PriorOptions",
    "build_module",
    "fit",
    "learn",
    "learn_mce_irl",
    "mce_occupancy",
    "separating_direction",
    "soft_value_iteration",
    "with_discount",
]
