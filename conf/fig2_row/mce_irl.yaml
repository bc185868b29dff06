# @package _global_
# One row of experiment=fig2_structure: method=mce_irl, planner=alpha_expansion, method.policy_set=one_state,
# label "mce_irl" in the evaluation records (what salnet.experiments.compare shows).
defaults:
  - override /method: mce_irl
  - override /planner: alpha_expansion

method:
  policy_set: one_state
label: mce_irl
