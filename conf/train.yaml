# Train a reward (and edge) model; see README "Configs and entry points".
#   python train.py method=maxent
#   python train.py env=grasp method=sal
#   python train.py -m experiment=fig2            # SAL, MaxEnt, MCE IRL + evaluation
# Defaults live in the dataclasses (salnet/experiments/schema.py and each env plug-in's Config);
# this file only selects the group options.
defaults:
  - train_schema          # structured-config schema (salnet.experiments.schema.TrainConfig)
  - _self_
  - env: gridworld
  - method: sal
  - planner: alpha_expansion
  - trainer: lbfgs
  - logger: tensorboard
  - experiment: null

hydra:
  run:    # unique per run: microseconds + a random id of the process
    dir: outputs/train/${now:%Y-%m-%d_%H-%M-%S.%f}_${salnet_id:}
  sweep:
    dir: outputs/train_multirun/${now:%Y-%m-%d_%H-%M-%S.%f}_${salnet_id:}
    subdir: ${hydra.job.num}_${method.name}
  job:
    chdir: false
