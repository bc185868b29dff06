# Grasping unknown objects in simulation (sec. 4.2, Table 2, Fig. 4); see README "Experiments".
#   python train.py env=grasp method=sal       # also maxent | amn | logreg (not mce_irl)
#   python evaluate.py env=grasp               # Fig. 4: retrains all four methods, 108 clouds
# The gridworld fields of the env schema keep their defaults and are unused here.
name: grasp
grasp:
  train_family: mug           # the single training object (mug | pitcher | pot | bucket)
  train_seed: 0               # training object, its view and the demonstrated grasps
  n_points: 2000              # candidate points per cloud (training and test)
  n_orient: 8                 # hand rolls per point
  k_points: 6                 # Euclidean kNN over points (paper: 6)
  k_orient: 2                 # angular kNN over rolls (paper: 2; the only supported value)
  n_demos: 6                  # demonstrated successful grasps (paper: six trajectories)
  roll_heuristic: fewest_collisions   # roll of amn / logreg: fewest_collisions | pca
  kernel_c: 1.0               # quadratic-kernel offset of R1
  test_families: [mug, pitcher, pot, bucket]
  n_test_objects: 9           # novel objects per family
  views_per_object: 3         # clouds per object (4 x 9 x 3 = 108 test clouds)
  eval_methods: [sal, maxent, amn, logreg]   # evaluate.py without checkpoints: retrain these
  eval_l2: 0.01               # their prior (train.py uses method.l2)
  eval_max_iter: 200          # their L-BFGS iterations (train.py uses trainer.max_iter)
  plots: true                 # fig4.png and Table 2 pictures q0_<method>_<family>.png
