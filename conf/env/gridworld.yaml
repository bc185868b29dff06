# 10 x 25 slippery gridworld, R = phi1 - 20 phi2 (sec. 4.1); schema and defaults:
# salnet.experiments.gridworld.GridworldConfig (training keys = train_gridworld keywords) and
# GridworldEvalConfig under env.eval (the Fig. 2 protocol = evaluate_gridworld keywords), e.g.
#   python train.py env.train_map=my_map.txt env.fixed_goal_weight=null
#   python evaluate.py weights=sal_paper env.eval.maps=[test1] env.eval.noise_levels=[0,0.5,1]
defaults:
  - gridworld_schema
  - _self_
