# @package _global_
# Issue 9: does the learned structure help? Fig. 2 protocol (as experiment=fig2) with SAL planned
# by Algorithm 2 (label sal) and by the MAP planner (sal_map), SAL learned with the planned
# neighbourhood (method.policy_set=one_state+planned) planned both ways (sal_planned,
# sal_planned_map), MaxEnt and MCE IRL, and SAL / MaxEnt / MCE IRL with planner=robust (issue 20:
# *_robust); one job per conf/fig2_row option:
#   python train.py -m experiment=fig2_structure hydra/launcher=joblib
#   python -m salnet.experiments.compare --compare-planners outputs/fig2_structure/<time>
defaults:
  - override /env: gridworld

evaluate_after: true
tags: [fig2, structure]

hydra:
  sweep:
    dir: outputs/fig2_structure/${now:%Y-%m-%d_%H-%M-%S.%f}_${salnet_id:}
    subdir: ${hydra.job.num}_${label}
  sweeper:
    params:
      +fig2_row: sal,sal_map,sal_planned,sal_planned_map,maxent,mce_irl,sal_robust,maxent_robust,mce_irl_robust
