# @package _global_
# One row of experiment=fig2_structure: method=maxent, planner=robust (issue 20: plan-time edge scale
# and reward temperature chosen on noised copies of the training map; base alpha_expansion),
# label "maxent_robust" in the evaluation records (what salnet.experiments.compare shows).
defaults:
  - override /method: maxent
  - override /planner: robust

method:
  policy_set: one_state
label: maxent_robust
