# Table 1 row "amn" (salnet.learn(method="amn")); l2 and policy_set: MethodConfig defaults.
name: amn
