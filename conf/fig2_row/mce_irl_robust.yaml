# @package _global_
# One row of experiment=fig2_structure: method=mce_irl, planner=robust (issue 20: plan-time edge scale
# and reward temperature chosen on noised copies of the training map; base alpha_expansion),
# label "mce_irl_robust" in the evaluation records (what salnet.experiments.compare shows).
defaults:
  - override /method: mce_irl
  - override /planner: robust

method:
  policy_set: one_state
label: mce_irl_robust
