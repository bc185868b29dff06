# MaxEnt weights reported in sec. 4.1: theta = (1.2, -20.7), no structure term.
method: maxent_paper
reward: [1.2, -20.7]
edge: []
