"""The planned neighbourhood's linear design agrees with its scores (the fixed-design path)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tabular import random_tabular

from salnet import StructuredMDP
from salnet.learning.planned import PlannedNeighbourhood
from salnet.model.likelihood import PolicyNeighbourhood


@pytest.mark.parametrize("with_base", [True, False])
def test_deviation_design_matches_scores_at_random_parameters(rng, with_base):
    T, phi, edges, mu0 = random_tabular(rng, 5, 3, 2)
    mdp = StructuredMDP(T, phi, edges, mu0, 0.9)
    expert = rng.integers(0, 3, size=5)
    base = PolicyNeighbourhood(mdp, expert, "one_state") if with_base else None
    hood = PlannedNeighbourhood(mdp, expert, base)
    for _ in range(4):
        hood.add(rng.integers(0, 3, size=5))
    D = 3
    J_r = torch.as_tensor(rng.normal(size=(mdp.num_pairs, D)))
    J_w = torch.as_tensor(rng.normal(size=(mdp.num_edges, D)))
    r0 = torch.as_tensor(rng.normal(size=mdp.num_pairs))
    w0 = torch.as_tensor(rng.normal(size=mdp.num_edges))
    x = torch.as_tensor(rng.normal(size=D))
    G = hood.deviation_design(J_r, J_w)
    assert G.shape == (hood.num_deviations, D)
    expected = hood.deviation_scores(r0 + J_r @ x, w0 + J_w @ x)
    np.testing.assert_allclose(
        (hood.deviation_scores(r0, w0) + G @ x).numpy(), expected.numpy(), atol=1e-10
    )
