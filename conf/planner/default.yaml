# The env's own planner (ExperimentEnv.default_planner) and planning discount (planning_discount):
# Algorithm 2 (alpha_expansion) with gamma 1 for the paper's gridworld (Fig. 2) and grasp (Fig. 4)
# experiments; for env=gym salnet.planning.DEFAULT_PLANNER (greedy: the only planner never below
# the learned reward planned without structure in salnet.experiments.studies.user_defaults) with
# the MDP's own discount, as the API. Pick another with planner=<name> (e.g. planner=map).
defaults:
  - default_schema
  - _self_
