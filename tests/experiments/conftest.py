"""Fixtures for the Hydra entry-point tests."""

from __future__ import annotations

import pytest
from hydra.core.global_hydra import GlobalHydra
from hydra_helpers import ROOT


@pytest.fixture
def entry(monkeypatch):
    """The train.py and evaluate.py modules (imported from the repository root)."""
    monkeypatch.syspath_prepend(str(ROOT))
    import evaluate
    import train

    GlobalHydra.instance().clear()
    yield train, evaluate
    GlobalHydra.instance().clear()
