# Algorithm 2 with alpha-expansion (the paper's choice for SAL).
name: alpha_expansion
horizon: 50               # planning horizon H (paper: trials of length 50)
discount: 1.0             # planning gamma (paper: 1); null: the test MDP's
options:
  backend: pymaxflow      # or scipy
  max_cycles: 100
