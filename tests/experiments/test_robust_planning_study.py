"""The robust-planning study's grasp rows (issue 20): the noised test clouds are the protocol's
at level 1, the edge-scaled planner is Algorithm 2 on c * w."""

from __future__ import annotations

import numpy as np
import torch

from salnet.envs import gridworld as gw
from salnet.experiments.studies.robust_planning import _EdgeScaled, _noised_test_scenes
from salnet.planning import make_planner


def test_level_one_clouds_are_the_protocols():
    from salnet.experiments.grasp import iter_test_scenes, resolve_test_objects

    objects = resolve_test_objects(["mug"], {})
    ours = next(iter(_noised_test_scenes(objects, 1, 0, 1.0)))
    theirs = next(iter_test_scenes(objects, n_test_objects=1, views_per_object=1, seed=0))
    assert (ours.family, ours.object, ours.view) == (theirs.family, theirs.object, theirs.view)
    np.testing.assert_array_equal(ours.scene.points, theirs.scene.points)
    np.testing.assert_array_equal(ours.scene.success, theirs.scene.success)
    noisier = next(iter(_noised_test_scenes(objects, 1, 0, 3.0)))
    assert not np.array_equal(noisier.scene.points, theirs.scene.points)


def test_edge_scaled_planner_is_algorithm2_on_scaled_weights():
    mdp = gw.make_gridworld_mdp(gw.load_shipped_map("train"))
    reward = mdp.features @ torch.tensor([1.0, -12.0], dtype=torch.float64)
    w = torch.full((mdp.num_edges,), 0.7, dtype=torch.float64)
    base = make_planner("alpha_expansion")
    for c in (0.0, 0.3, 1.0):
        got = _EdgeScaled(c).plan(mdp, reward, w, 10).policy
        assert torch.equal(got, base.plan(mdp, reward, c * w, 10).policy)
