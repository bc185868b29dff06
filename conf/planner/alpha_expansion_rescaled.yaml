# Algorithm 2 with the learned edge weights first put on its per-step scale
# (salnet.planning.per_step_edge_weights: w_e / max(d(i), d(j), mean d), d the occupancy of the
# greedy policy under the test MDP's own objective).
name: alpha_expansion_rescaled
horizon: 50
discount: 1.0
options:
  backend: pymaxflow
  max_cycles: 100
  min_occupancy: 1.0        # floor of the occupancy, relative to its mean
