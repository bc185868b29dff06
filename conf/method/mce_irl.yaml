# Maximum causal entropy IRL (Ziebart 2010), salnet.learn(method="mce_irl"); policy_set unused.
name: mce_irl
