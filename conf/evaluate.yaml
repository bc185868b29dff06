# Evaluate a learned model versus feature noise (Fig. 2(e, f)); see README "Experiments".
#   python evaluate.py checkpoint=outputs/train/<run>/checkpoint.pt
#   python evaluate.py weights=sal_paper            # the paper's reported SAL weights
#   python evaluate.py weights.reward=[1.2,-18.0] weights.edge=[0.28] weights.method=sal
#   python evaluate.py env=grasp                   # Fig. 4 (sec. 4.2); no checkpoint needed
defaults:
  - evaluate_schema       # structured-config schema (salnet.experiments.schema.EvaluateConfig)
  - _self_
  - env: gridworld
  - planner: alpha_expansion
  - logger: tensorboard
  - eval: fig2
  - weights: none
  - experiment: null

checkpoint: ???           # a train.py checkpoint.pt, unless weights.reward is given or env=grasp
checkpoints: []           # env=grasp: train.py env=grasp checkpoints; empty: retrain all methods
seed: 0                   # common random numbers: same seed, same noise maps and trials
threads: 1                # torch intra-op threads (1 is fastest for these small problems)
progress: true
tags: []

hydra:
  run:
    dir: outputs/evaluate/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: outputs/evaluate_multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${weights.method}
  job:
    chdir: false
