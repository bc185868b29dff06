"""Fixtures of the planning tests."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture
def rng() -> np.random.Generator:
    """The planning tests' generator (their random problems were drawn from this seed;
    ``test_mrf.py`` keeps its own)."""
    return np.random.default_rng(20120924)
