# @package _global_
# One row of experiment=fig2_structure: method=maxent, planner=alpha_expansion, method.policy_set=one_state,
# label "maxent" in the evaluation records (what salnet.experiments.compare shows).
defaults:
  - override /method: maxent
  - override /planner: alpha_expansion

method:
  policy_set: one_state
label: maxent
