# Algorithm 2 with alpha-expansion (the paper's choice for SAL); planning gamma 1 (paper).
# options: keywords of AlphaExpansionPlanner (backend: pymaxflow | scipy, max_cycles), defaults the class's.
# Options and their defaults come from the planner class (planner/<name>_schema).
defaults:
  - alpha_expansion_schema
  - _self_
