# Grasping unknown objects in simulation (sec. 4.2, Table 2, Fig. 4); schema and defaults:
# salnet.experiments.grasp.GraspConfig (training object, cloud, graph, roll rule) and
# GraspEvalConfig under env.eval (test objects: family names or mesh paths, retrained methods).
#   python train.py env=grasp method=sal       # also maxent | amn | logreg (not mce_irl)
#   python evaluate.py env=grasp               # Fig. 4: retrains all four methods, 108 clouds
#   python evaluate.py env=grasp env.eval.test_objects=[mug,/path/to/my_mug.obj]
defaults:
  - grasp_schema
  - _self_
