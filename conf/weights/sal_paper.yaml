# SAL weights reported in sec. 4.1: theta = (1.2, -18.0), lambda = 0.28.
method: sal_paper
reward: [1.2, -18.0]
edge: [0.28]
