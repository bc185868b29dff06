"""Planning in structured MDPs (Boularias, Kroemer & Peters 2012, section 3.6).

Algorithm 2 of the paper reduces finite-horizon planning to a sequence of MAP
inference problems in a Potts Markov random field; :mod:`salnet.planning.mrf`
holds that inference layer.
"""

from salnet.planning.map_planner import (
    MAP_STARTS,
    MAP_WARM_START,
    MAPPlanner,
    RescaledAlphaExpansionPlanner,
    model_score,
    per_step_edge_weights,
)
from salnet.planning.mrf import PottsGraph, alpha_expansion, exact_map, icm, potts_energy
from salnet.planning.planners import (
    PLANNERS,
    AlphaExpansionPlanner,
    ExactPlanner,
    GreedyPlanner,
    ICMPlanner,
    Planner,
    PlanResult,
    StationaryPlanResult,
    make_planner,
)
from salnet.planning.robust import RobustPlanner, TemperedModel, policy_return
from salnet.planning.with_model import DEFAULT_PLANNER, PLAN_STARTS, plan_with_model, planner_inputs

__all__ = [
    "DEFAULT_PLANNER",
    "MAP_STARTS",
    "MAP_WARM_START",
    "PLANNERS",
    "PLAN_STARTS",
    "AlphaExpansionPlanner",
    "ExactPlanner",
    "GreedyPlanner",
    "ICMPlanner",
    "MAPPlanner",
    "PlanResult",
    "Planner",
    "PottsGraph",
    "RescaledAlphaExpansionPlanner",
    "RobustPlanner",
    "StationaryPlanResult",
    "TemperedModel",
    "alpha_expansion",
    "exact_map",
    "icm",
    "make_planner",
    "model_score",
    "per_step_edge_weights",
    "plan_with_model",
    "planner_inputs",
    "policy_return",
    "potts_energy",
]
