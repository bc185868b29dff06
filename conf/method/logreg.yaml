# Table 1 row "logreg" (salnet.learn(method="logreg")); l2 and policy_set: MethodConfig defaults.
name: logreg
