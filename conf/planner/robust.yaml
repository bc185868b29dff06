# Plans that survive feature noise (issue 20, salnet.planning.robust): the base planner with the
# plan-time edge scale c and reward temperature k chosen by the model's own clean return on noised
# copies of the training task, under the env's declared noise model (env.noise; without one the
# run is refused). options: base, edge_scales, temperatures, draws, temperature_features, search,
# max_grid, start, base_options, rule (mean | lcb), lcb_z, clean_tolerance, race_z (racing over
# the validation draws), adaptive ((0, 1) where the test task reads as noise-free). The choice and its
# validation table go to checkpoint.pt (evaluate.py reuses them) and the evaluation outputs.
# Options and their defaults come from the planner class (planner/<name>_schema).
defaults:
  - robust_schema
  - _self_
