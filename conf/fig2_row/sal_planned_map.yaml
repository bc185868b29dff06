# @package _global_
# One row of experiment=fig2_structure: method=sal, planner=map, method.policy_set=one_state+planned,
# label "sal_planned_map" in the evaluation records (what salnet.experiments.compare shows).
defaults:
  - override /method: sal
  - override /planner: map

method:
  policy_set: one_state+planned
label: sal_planned_map
