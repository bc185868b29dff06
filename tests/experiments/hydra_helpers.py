"""Helpers for the Hydra entry-point tests (a plain module: conftest names can collide)."""

from __future__ import annotations

from pathlib import Path

from hydra import compose, initialize
from hydra.core.global_hydra import GlobalHydra

ROOT = Path(__file__).resolve().parents[2]


def compose_config(name: str, overrides: list[str]):
    """``conf/<name>.yaml`` composed with ``overrides`` (Hydra's global state reset around it)."""
    GlobalHydra.instance().clear()
    try:
        with initialize(config_path="../../conf", version_base="1.3"):
            return compose(config_name=name, overrides=overrides)
    finally:
        GlobalHydra.instance().clear()
