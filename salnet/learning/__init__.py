"""Learning: the learner registry, its typed options and the Table 1 methods (paper section 3.5).

``learn(mdp, demos, method=..., prior=PriorOptions(...), ...)`` dispatches through
:data:`LEARNERS`; the flat keywords (``l2=``, ``policy_set=``, ...) map onto the option objects
of :mod:`salnet.learning.options`. Learning imports no planner (``salnet.learn`` supplies one for
the planned policy sets).
"""

from salnet.learning.lbfgs import FitResult, fit, separating_direction
from salnet.learning.learners import LEARNERS, Learner, learn, learn_table1, learn_with
from salnet.learning.mce_irl import learn_mce_irl
from salnet.learning.metrics import ListMetrics, Metrics, NullMetrics, TensorBoardMetrics
from salnet.learning.model import LearnedModel
from salnet.learning.modules import build_module
from salnet.learning.options import (
    LearnOptions,
    ModelOptions,
    NeighbourhoodOptions,
    OptimizerOptions,
    PriorOptions,
)
from salnet.learning.sal import METHODS, with_discount
from salnet.model.demonstrations import Demonstration
from salnet.model.soft import mce_occupancy, soft_value_iteration

__all__ = [
    "LEARNERS",
    "METHODS",
    "Demonstration",
    "FitResult",
    "LearnOptions",
    "LearnedModel",
    "Learner",
    "ListMetrics",
    "Metrics",
    "ModelOptions",
    "NeighbourhoodOptions",
    "NullMetrics",
    "OptimizerOptions",
    "PriorOptions",
    "TensorBoardMetrics",
    "build_module",
    "fit",
    "learn",
    "learn_mce_irl",
    "learn_table1",
    "learn_with",
    "mce_occupancy",
    "separating_direction",
    "soft_value_iteration",
    "with_discount",
]
