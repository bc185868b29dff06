"""Planning in structured MDPs (Boularias, Kroemer & Peters 2012, section 3.6).

Algorithm 2 of the paper reduces finite-horizon planning to a sequence of MAP
inference problems in a Potts Markov random field; :mod:`salnet.planning.mrf`
holds that inference layer.
"""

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

__all__ = [
    "PLANNERS",
    "AlphaExpansionPlanner",
    "ExactPlanner",
    "GreedyPlanner",
    "ICMPlanner",
    "PlanResult",
    "Planner",
    "PottsGraph",
    "StationaryPlanResult",
    "alpha_expansion",
    "exact_map",
    "icm",
    "make_planner",
    "potts_energy",
]
