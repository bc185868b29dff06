"""bench/grasp_structure.py (``structure_benefit.py --envs grasp``): every row plans on the same
clouds, and its rates and paired differences recount from the per-cloud episodes."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import grasp_structure as gs

pytest.importorskip("embreex")


@pytest.mark.slow
def test_reduced_grasp_rows_recount_from_episodes():
    res = gs.run_grasp(argparse.Namespace(seed=0, l2=1e-2, grasp_objects=1, grasp_views=1))
    eps = res["episodes"]
    clouds = {(e["family"], e["object"], e["view"]) for e in eps}
    assert len(clouds) == res["protocol"]["clouds"] == len(gs.FAMILIES)
    labels = [r[0] for r in gs.GRASP_ROWS]
    succ = {
        lab: {
            (e["family"], e["object"], e["view"]): float(e["success"])
            for e in eps
            if e["method"] == lab
        }
        for lab in labels
    }
    assert all(set(v) == clouds for v in succ.values())  # every row on every cloud
    for row in res["grasp_rows"]:
        mine = np.array([succ[row["row"]][c] for c in sorted(clouds)])
        ref = np.array([succ["MaxEnt"][c] for c in sorted(clouds)])
        assert row["rate"] == pytest.approx(mine.mean())
        assert row["vs_maxent"] == pytest.approx((mine - ref).mean())
    assert res["models"]["maxent"]["lambda"] == []
    assert res["models"]["sal_planned"]["planned"]["rounds"] >= 1
