# Algorithm 2 with iterated conditional modes.
name: icm
horizon: 50
discount: 1.0
options:
  max_iters: 100
