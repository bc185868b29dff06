# Any discrete Gymnasium environment with a tabular model env.unwrapped.P, or a seals tabular
# model (seals/...: read by salnet.envs.gym.from_seals) (needs the gym extra);
# schema and defaults: salnet.experiments.gym.GymConfig and GymEvalConfig under env.eval.
#   python train.py env=gym env.id=FrozenLake-v1 method=sal
#   python train.py env=gym env.id=CliffWalking-v0 env.eval.horizon=100 evaluate_after=true
#   python train.py env=gym env.id=Taxi-v3 env.demonstrations=episodes env.epsilon=0.2
#   python train.py env=gym env.id=seals/CliffWorld7x4-v0 evaluate_after=true
#   python evaluate.py env=gym env.id=FrozenLake-v1 checkpoint=outputs/train/<run>/checkpoint.pt
defaults:
  - gym_schema
  - _self_
