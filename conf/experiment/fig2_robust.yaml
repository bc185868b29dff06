# @package _global_
# Honest variant: 30 noise maps per level (between-draw SE), every cell may be noised, trials
# start anywhere. Same training as fig2.
#   python train.py -m experiment=fig2_robust hydra/launcher=joblib
defaults:
  - fig2

env:
  eval:
    noise_draws: 30
    num_trials: 90000
    noise_pool: all
    start: uniform
tags: [fig2, robust]

hydra:
  sweep:
    dir: outputs/fig2_robust/${now:%Y-%m-%d_%H-%M-%S.%f}_${salnet_id:}
