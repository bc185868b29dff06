# L-BFGS with strong-Wolfe line search (salnet.learning.fit).
name: lbfgs
max_iter: 200
tol_grad: 1.0e-7
tol_change: 1.0e-12
check_separable: true     # exact LP: warns when the MLE does not exist (l2 sets the scale)
progress: true
