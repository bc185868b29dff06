# L-BFGS with strong-Wolfe line search (salnet.learning.fit); defaults: TrainerConfig.
name: lbfgs
