# 10 x 25 slippery gridworld, R = phi1 - 20 phi2 (sec. 4.1); the learning MDP of the trainer.
name: gridworld
train_map: train          # shipped name (train, test1, test2) or a path to an ASCII map
slip: 0.05                # random move to one of the four neighbours (paper: 5%)
expert_discount: 0.95     # value-iteration expert
true_weights: [1.0, -20.0]
learning_discount: 0.95   # gamma of the likelihood (AMN / logreg force 0)
learning_horizon: null    # null: discounted; an int: finite-horizon learning
mu0_scale: states         # "states": mu0 = 1 on every start state (paper); or a total mass
learning_start: uniform   # start states of the learning MDP: uniform | free
