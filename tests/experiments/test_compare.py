"""Paired differences over common noise draws, against hand-computed values."""

from __future__ import annotations

import math

import pytest

from salnet.experiments.compare import paired_differences, paired_table


def _rec(method, noise, draws):
    return {"method": method, "map": "test1", "noise": noise, "draw_means": draws,
            "mean": sum(draws) / len(draws)}


def test_paired_differences_by_hand():
    # draws differ a lot (unpaired SE large) but SAL - MaxEnt is 1, 2, 3 on the same draws
    recs = [_rec("sal", 1.0, [11.0, 22.0, 33.0]), _rec("maxent", 1.0, [10.0, 20.0, 30.0]),
            _rec("sal", 0.6, [5.0, 5.0, 5.0]), _rec("maxent", 0.6, [6.0, 6.0, 6.0]),
            _rec("maxent", 0.0, [1.0, 2.0])]  # no SAL record at 0 %: skipped
    rows = {r["noise"]: r for r in paired_differences(recs)}
    assert set(rows) == {0.6, 1.0}
    assert rows[1.0]["diff"] == pytest.approx(2.0)
    assert rows[1.0]["se"] == pytest.approx(1.0 / math.sqrt(3))  # std(1, 2, 3) = 1
    assert rows[0.6]["diff"] == pytest.approx(-1.0) and rows[0.6]["se"] == pytest.approx(0.0)
    table = paired_table(list(rows.values()))
    # mean over >= 60 %: (-1 + 2) / 2 = 0.5, SE sqrt(0 + 1/3) / 2 = 0.289
    assert "**+0.500 ± 0.289**" in table and "| test1 | maxent |" in table


def test_records_without_draw_means_are_skipped():
    assert paired_differences([{"method": "sal", "map": "m", "noise": 0.0, "mean": 1.0}]) == []
    assert paired_table([]) == ""
