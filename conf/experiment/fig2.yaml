# @package _global_
# Fig. 2(e, f): train SAL, MaxEnt IRL and MCE IRL on Fig. 2(a), evaluate each on both test maps
# at 0..100% noise (same seed: common random numbers), then aggregate:
#   python train.py -m experiment=fig2
#   python -m salnet.experiments.compare outputs/fig2/<time>
# Parallel: add hydra/launcher=joblib (or submitit_local / submitit_slurm).
defaults:
  - override /env: gridworld
  - override /planner: alpha_expansion

evaluate_after: true
tags: [fig2]

hydra:
  sweep:
    dir: outputs/fig2/${now:%Y-%m-%d_%H-%M-%S.%f}_${salnet_id:}
  sweeper:
    params:
      method: sal,maxent,mce_irl
