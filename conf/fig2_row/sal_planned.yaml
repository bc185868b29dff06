# @package _global_
# One row of experiment=fig2_structure: method=sal, planner=alpha_expansion, method.policy_set=one_state+planned,
# label "sal_planned" in the evaluation records (what salnet.experiments.compare shows).
defaults:
  - override /method: sal
  - override /planner: alpha_expansion

method:
  policy_set: one_state+planned
label: sal_planned
