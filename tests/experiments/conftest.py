"""Fixtures of the entry-point tests: the entry modules (:func:`entry`), the smoke config
(:func:`smoke`) and a script runner (:func:`script`); the ``rng`` fixture is the suite's
(``tests/conftest.py``)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import pytest
from hydra.core.global_hydra import GlobalHydra
from hydra_helpers import ROOT, SMOKE_EVAL, SMOKE_TRAIN, run_script, typed_config


@pytest.fixture
def entry(monkeypatch: pytest.MonkeyPatch) -> Iterator[tuple[ModuleType, ModuleType]]:
    """The train.py and evaluate.py modules (imported from the repository root)."""
    monkeypatch.syspath_prepend(str(ROOT))
    import evaluate
    import train

    GlobalHydra.instance().clear()
    yield train, evaluate
    GlobalHydra.instance().clear()


@dataclass(frozen=True)
class Smoke:
    """The smoke config: ``train`` / ``eval`` override lists and typed configs built on them."""

    train: tuple[str, ...] = SMOKE_TRAIN
    eval: tuple[str, ...] = SMOKE_EVAL

    def train_config(self, *overrides: str) -> Any:
        """A ``TrainConfig`` of seconds (``overrides`` last)."""
        return typed_config("train", [*self.train, *overrides])

    def evaluate_config(self, *overrides: str) -> Any:
        """An ``EvaluateConfig`` with the smoke protocol (``overrides`` last)."""
        return typed_config("evaluate", ["logger=none", "progress=false", *self.eval, *overrides])


@pytest.fixture
def smoke() -> Smoke:
    """The smoke config (:class:`Smoke`)."""
    return Smoke()


@pytest.fixture
def script() -> Callable[..., Any]:
    """Runs ``python <script> ...`` from the repository root (``hydra_helpers.run_script``)."""
    return run_script
