# Train a reward (and edge) model on the gridworld of sec. 4.1; see README "Experiments".
#   python train.py method=maxent
#   python train.py -m experiment=fig2            # SAL, MaxEnt, MCE IRL + evaluation
defaults:
  - train_schema          # structured-config schema (salnet.experiments.schema.TrainConfig)
  - _self_
  - env: gridworld
  - method: sal
  - planner: alpha_expansion
  - trainer: lbfgs
  - logger: tensorboard
  - eval: fig2
  - experiment: null

seed: 0
threads: 1                # torch intra-op threads (1 is fastest for these small problems)
evaluate_after: false     # true: evaluate in this run's directory (results.json, PNGs)
tags: []

hydra:
  run:
    dir: outputs/train/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: outputs/train_multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${method.name}
  job:
    chdir: false
