# Algorithm 2 with iterated conditional modes (options: max_iters).
# Options and their defaults come from the planner class (planner/<name>_schema).
defaults:
  - icm_schema
  - _self_
