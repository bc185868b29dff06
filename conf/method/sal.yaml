# Table 1 row "sal" (salnet.learn(method="sal")); l2 and policy_set: MethodConfig defaults.
name: sal
