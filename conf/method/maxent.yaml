# Table 1 row "maxent" (salnet.learn(method="maxent")); l2 and policy_set: MethodConfig defaults.
name: maxent
