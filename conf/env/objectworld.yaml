# Objectworld (Levine et al. 2011): nonlinear rewards, EVD on unseen worlds.
# Schema and defaults: salnet.experiments.objectworld.ObjectworldConfig (env.eval: transfer_seeds).
#   python train.py env=objectworld method=maxent evaluate_after=true
#   python train.py env=objectworld method.reward_model._target_=salnet.model.nets.MLPReward +method.reward_model.hidden=[32] method.restarts=2
defaults:
  - objectworld_schema
  - _self_
