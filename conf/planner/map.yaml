# The model-consistent MAP planner (salnet.planning.map_planner): the stationary policy that
# maximises SAL's own score sum_s mu0(s) V^pi(s) + sum_e w_e [pi(i) = pi(j)] over the planning
# horizon, by monotone MRF policy iteration from several expert-free starts
# (options: backend, max_cycles, max_iters, single_moves, starts, ascent: "path" = the earlier
# ascent and its plans, "batched" = several exact moves per factorisation, faster, other optima).
# Options and their defaults come from the planner class (planner/<name>_schema).
defaults:
  - map_schema
  - _self_
