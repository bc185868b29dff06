# Per-state argmax of Q^t, ignoring the structure graph (the MaxEnt / lambda = 0 planner).
# Options and their defaults come from the planner class (planner/<name>_schema).
defaults:
  - greedy_schema
  - _self_
