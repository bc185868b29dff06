# Table 1 row "maxent" (salnet.learning.learn).
name: maxent
l2: 0.01                  # isotropic Gaussian prior
fixed_goal_weight: 1.0    # theta_1 pinned (normalisation); null learns it
policy_set: one_state     # policies differing from the expert in at most one state (paper)
