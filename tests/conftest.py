"""Shared fixtures (brute-force helpers live in tests/tabular.py)."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch
from hypothesis import settings

# The tests run many tiny tensor ops; OpenMP worker threads only add contention (on a busy
# two-core machine they made the suite 5x slower).
torch.set_num_threads(1)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


# Property tests draw the same examples on every run (CI must not depend on luck); run with
# HYPOTHESIS_PROFILE=explore to search with fresh random examples.
settings.register_profile("salnet", derandomize=True, deadline=None)
settings.register_profile("explore", deadline=None, max_examples=500)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "salnet"))
