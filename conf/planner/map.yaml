# The model-consistent MAP planner (salnet.planning.map_planner): the stationary policy that
# maximises SAL's own score sum_s mu0(s) V^pi(s) + sum_e w_e [pi(i) = pi(j)] over the planning
# horizon, by monotone MRF policy iteration from several expert-free starts.
name: map
horizon: 50               # finite horizon of the score (the trial length of Fig. 2)
discount: 1.0             # planning gamma (paper: 1); null: the test MDP's
options:
  backend: pymaxflow      # alpha-expansion min-cut backend, or scipy
  max_cycles: 100         # alpha-expansion passes per improvement step
  max_iters: 200          # accepted improvement steps per start
  single_moves: 16        # one-state moves tried when the MRF step does not raise the score
  starts: [greedy, algorithm2, reward]
