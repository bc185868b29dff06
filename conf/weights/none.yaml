# No weights: evaluate.py reads checkpoint=...
method: weights
reward: null
edge: []
