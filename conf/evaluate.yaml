# Evaluate learned models with the env's protocol; see README "Configs and entry points".
#   python evaluate.py checkpoint=outputs/train/<run>/checkpoint.pt
#   python evaluate.py weights=sal_paper            # the paper's reported SAL weights
#   python evaluate.py weights.reward=[1.2,-18.0] weights.edge=[0.28] weights.method=sal
#   python evaluate.py env=grasp                   # Fig. 4 (sec. 4.2); retrains, no checkpoint
defaults:
  - evaluate_schema       # structured-config schema (salnet.experiments.schema.EvaluateConfig)
  - _self_
  - env: gridworld
  - planner: default     # the env's own: Algorithm 2 for gridworld / grasp, map for gym
  - logger: tensorboard
  - weights: none
  - experiment: null

hydra:
  run:
    dir: outputs/evaluate/${now:%Y-%m-%d_%H-%M-%S.%f}_${salnet_id:}
  sweep:
    dir: outputs/evaluate_multirun/${now:%Y-%m-%d_%H-%M-%S.%f}_${salnet_id:}
    subdir: ${hydra.job.num}_${weights.method}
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
  help:   # the groups evaluate.py uses (Hydra's default lists every folder of conf/)
    app_name: evaluate.py
    template: |-
      evaluate.py (salnet); README "Configs and entry points".

      Groups (env, planner, logger, weights, experiment): pick an option with group=option, e.g. planner=greedy;
      the options are the files conf/<group>/<option>.yaml (env: also registered plug-ins).
      Examples:
        python evaluate.py checkpoint=outputs/train/<run>/checkpoint.pt
        python evaluate.py weights=sal_paper env.eval.noise_levels=[0,0.5,1]
        python evaluate.py env=grasp
      Flags: overwrite=true (replace the outputs of an earlier run in that folder), resume=true (skip finished jobs, take over a killed run's lock).

      == Config (override anything: key=value) ==
      $CONFIG
