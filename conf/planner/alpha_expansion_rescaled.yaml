# Algorithm 2 with the learned edge weights first put on its per-step scale
# (salnet.planning.per_step_edge_weights: w_e / max(d(i), d(j), min_occupancy * mean d), d the
# occupancy of the greedy policy under the test MDP's own objective).
# Options and their defaults come from the planner class (planner/<name>_schema).
defaults:
  - alpha_expansion_rescaled_schema
  - _self_
