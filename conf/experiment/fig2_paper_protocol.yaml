# @package _global_
# Fig. 2(e, f) as literally described: one noise map per level, 1e5 trials on it, theta_1 free
# (the paper reports 1.2, so it was not pinned). Error bars are then Monte Carlo only and the
# curve depends on which cells the single draw noised.
#   python train.py -m experiment=fig2_paper_protocol
defaults:
  - fig2

method:
  l2: 0.001
env:
  fixed_goal_weight: null
  eval:
    noise_draws: 1
tags: [fig2, paper_protocol]

hydra:
  sweep:
    dir: outputs/fig2_paper_protocol/${now:%Y-%m-%d_%H-%M-%S.%f}_${salnet_id:}
