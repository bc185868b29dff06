"""Paired differences over common noise draws, against hand-computed values."""

from __future__ import annotations

import math

import pytest

from salnet.experiments.compare import paired_differences, paired_table


def _rec(method, noise, draws):
    return {
        "method": method,
        "map": "test1",
        "noise": noise,
        "draw_means": draws,
        "mean": sum(draws) / len(draws),
    }


def test_paired_differences_by_hand():
    # draws differ a lot (unpaired SE large) but SAL - MaxEnt is 1, 2, 3 on the same draws
    recs = [
        _rec("sal", 1.0, [11.0, 22.0, 33.0]),
        _rec("maxent", 1.0, [10.0, 20.0, 30.0]),
        _rec("sal", 0.6, [5.0, 5.0, 5.0]),
        _rec("maxent", 0.6, [6.0, 6.0, 6.0]),
        _rec("maxent", 0.0, [1.0, 2.0]),
    ]  # no SAL record at 0 %: skipped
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


def _job(root, name, method, *, status="finished", results=True, text=None, protocol=None):
    import json

    from salnet.experiments.runs import Manifest

    job = root / name
    (job / ".hydra").mkdir(parents=True)
    if results:
        recs = [_rec(method, p, [1.0, 2.0]) for p in (0.0, 1.0)]
        for r in recs:
            r.update(stderr=0.1, stderr_draws=0.5)
        payload = {"records": recs, **({"protocol": protocol} if protocol else {})}
        (job / "results.json").write_text(text if text is not None else json.dumps(payload))
    if status is not None:
        m = Manifest(kind="train", config_hash="x")
        if status == "finished":
            m.finish(job)
        else:
            m.write(job)
    return job


def test_compare_refuses_a_sweep_that_is_not_whole(tmp_path):
    from salnet.experiments.compare import collect_results, compare

    _job(tmp_path, "0_sal", "sal")
    _job(tmp_path, "1_maxent", "maxent")
    assert len(collect_results([tmp_path])) == 4
    _job(tmp_path, "2_mce_irl", "mce_irl", results=False, status="running")  # interrupted
    _job(tmp_path, "3_amn", "amn", status="running")  # results, unfinished
    _job(tmp_path, "4_sal", "sal")  # a second SAL run
    _job(tmp_path, "5_logreg", "logreg", text='{"records": [{"meth')  # truncated
    with pytest.raises(ValueError) as err:
        compare([tmp_path])
    msg = str(err.value)
    assert "missing: " in msg and "2_mce_irl has no results.json" in msg
    assert "incomplete: " in msg and "3_amn (manifest status 'running')" in msg
    assert "duplicated: " in msg and "4_sal repeats cells of" in msg and "0_sal" in msg
    assert "unreadable: " in msg and "5_logreg/results.json (JSONDecodeError" in msg
    assert not (tmp_path / "comparison.md").exists()
    paths = compare([tmp_path], allow_incomplete=True)  # loud warning, complete jobs only
    table = paths["md"].read_text()
    assert "test1 / sal" in table and "test1 / maxent" in table and "amn" not in table


def test_compare_refuses_runs_of_different_protocols(tmp_path):
    from salnet.experiments.compare import collect_results

    _job(tmp_path, "0_sal", "sal", protocol={"num_trials": 1000, "seed": 0})
    _job(tmp_path, "1_maxent", "maxent", protocol={"num_trials": 1000, "seed": 0})
    assert len(collect_results([tmp_path])) == 4
    _job(tmp_path, "2_amn", "amn", protocol={"num_trials": 50, "seed": 0})
    with pytest.raises(
        ValueError,
        match=r"mixed: .*2_amn was evaluated with another protocol "
        r"than .*0_sal \(differs in \['num_trials'\]\)",
    ):
        collect_results([tmp_path])
