# @package _global_
# Honest variant: 30 noise maps per level (between-draw SE), every cell may be noised, trials
# start anywhere. Same training as fig2.
#   python train.py -m experiment=fig2_honest hydra/launcher=joblib
# (named fig2_robust before issue 20; that name still works, with a deprecation warning, and is
# unrelated to planner=robust)
defaults:
  - fig2

env:
  eval:
    noise_draws: 30
    num_trials: 90000
    noise_pool: all
    start: uniform
tags: [fig2, honest]

hydra:
  sweep:
    dir: outputs/fig2_honest/${now:%Y-%m-%d_%H-%M-%S.%f}_${salnet_id:}
