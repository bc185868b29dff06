# @package _global_
# Deprecated name of experiment=fig2_honest (the "honest variant" of Fig. 2: 30 noise draws,
# every cell noisable, uniform start), renamed because it has nothing to do with planner=robust.
# It still works; the run logs a deprecation warning (the tag below).
defaults:
  - fig2_honest

tags: [fig2, honest, "deprecated:experiment=fig2_robust is experiment=fig2_honest"]
