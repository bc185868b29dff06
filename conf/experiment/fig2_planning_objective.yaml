# @package _global_
# Fig. 2(e, f) with the likelihood of the *planning* objective: learn on a finite horizon of 50
# steps with gamma = 1 (what Algorithm 2 and the evaluation use) instead of the discounted
# gamma = 0.95 likelihood. The grid is not layered, so the one-state set is re-solved exactly
# (~3 s per fit). Learns SAL lambda / theta1 = 0.25 (paper: 0.23) and theta2 / theta1 = -20.1.
#   python train.py -m experiment=fig2_planning_objective
defaults:
  - fig2

env:
  learning_discount: 1.0
  learning_horizon: 50
tags: [fig2, planning_objective]

hydra:
  sweep:
    dir: outputs/fig2_planning_objective/${now:%Y-%m-%d_%H-%M-%S.%f}_${salnet_id:}
