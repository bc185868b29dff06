"""The README's Gymnasium example runs verbatim and its exact return matches its rollouts."""

from __future__ import annotations

import re
import runpy
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[2] / "README.md"


def readme_block(tag: str) -> str:
    """The ```python block that follows ``<!-- readme-test: tag -->`` in the README."""
    m = re.search(
        rf"<!-- readme-test: {tag} -->\s*```python\n(.*?)```", README.read_text(), re.DOTALL
    )
    assert m, f"README has no block tagged {tag}"
    return m.group(1)


def test_gymnasium_example_runs_and_is_exact(tmp_path):
    pytest.importorskip("gymnasium")
    code = readme_block("gym-example")
    assert len(code.strip().splitlines()) < 20
    script = tmp_path / "readme_gym_example.py"
    script.write_text(code)
    ns = runpy.run_path(str(script))
    stats, exact = ns["stats"], ns["task"].expected_return(ns["policy"])
    assert abs(exact - stats.mean) <= 4 * stats.stderr
    assert exact > 0.5  # the plan reaches the goal more often than not (the expert: 0.73)
