"""Shared fixtures for the grasp simulation tests."""

from __future__ import annotations

import numpy as np
import pytest

from salnet.envs.grasp import GraspScene, make_object, make_scene
from salnet.envs.grasp.objects import GraspObject


@pytest.fixture
def rng() -> np.random.Generator:
    """A fresh seeded generator per test."""
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def mug() -> GraspObject:
    """One generated mug, shared by all tests (read-only)."""
    return make_object("mug", np.random.default_rng(7))


@pytest.fixture(scope="session")
def mug_scene() -> GraspScene:
    """A full mug scene whose camera sees the handle (seed chosen so it does)."""
    for seed in range(20):
        scene = make_scene("mug", np.random.default_rng(seed))
        if scene.on_handle is not None and scene.on_handle.sum() >= 50:
            return scene
    raise RuntimeError("no mug scene with a visible handle in 20 seeds")
