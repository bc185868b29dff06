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
  - planner: default     # the env's own: Algorithm 2 for gridworld / grasp, map for gym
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
  # salnet writes .hydra/*.yaml itself once the run is accepted (a refused run rewrites
  # nothing); the guard refuses used or locked sweep folders before Hydra writes multirun.yaml
  output_subdir: null
  callbacks:
    salnet_sweep_guard:
      _target_: salnet.experiments.hydra_glue.SweepGuard
  job_logging:
    handlers:
      file:
        delay: true   # the job log is created by the first record, not before salnet's checks
  help:   # the groups train.py uses (Hydra's default lists every folder of conf/)
    app_name: train.py
    template: |-
      train.py (salnet); README "Configs and entry points".

      Groups (env, method, planner, trainer, logger, experiment): pick an option with group=option, e.g. method=maxent;
      the options are the files conf/<group>/<option>.yaml (env: also registered plug-ins).
      Examples:
        python train.py method=maxent trainer.max_iter=50
        python train.py env=grasp method=sal
        python train.py -m experiment=fig2 hydra/launcher=joblib
      Flags: overwrite=true (replace the outputs of an earlier run in that folder), resume=true (skip finished jobs, take over a killed run's lock).

      == Config (override anything: key=value) ==
      $CONFIG
