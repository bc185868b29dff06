# Per-state argmax of Q^t, ignoring the structure graph (the MaxEnt / lambda = 0 planner).
name: greedy
horizon: 50
discount: 1.0
options: {}
