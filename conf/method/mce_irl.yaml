# Maximum causal entropy IRL (Ziebart 2010) baseline (salnet.learning.mce_irl.learn_mce_irl).
name: mce_irl
l2: 0.01
fixed_goal_weight: 1.0
policy_set: one_state     # unused by MCE IRL (its likelihood is over trajectories)
