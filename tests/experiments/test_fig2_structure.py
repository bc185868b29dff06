"""experiment=fig2_structure (issue 9): one job per conf/fig2_row option, each row the method,
planner and policy set it names, labelled apart so that compare puts them side by side."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf

from salnet.experiments.compare import compare
from salnet.experiments.runner import build_planner, check_config
from salnet.experiments.schema import TrainConfig, register_configs
from salnet.planning import MAPPlanner, RobustPlanner
from salnet.planning.planners import AlphaExpansionPlanner

ROOT = Path(__file__).resolve().parents[2]
ROWS = {  # label: (method, planner, policy_set)
    "sal": ("sal", "alpha_expansion", "one_state"),
    "sal_map": ("sal", "map", "one_state"),
    "sal_planned": ("sal", "alpha_expansion", "one_state+planned"),
    "sal_planned_map": ("sal", "map", "one_state+planned"),
    "maxent": ("maxent", "alpha_expansion", "one_state"),
    "mce_irl": ("mce_irl", "alpha_expansion", "one_state"),
    "sal_robust": ("sal", "robust", "one_state"),
    "maxent_robust": ("maxent", "robust", "one_state"),
    "mce_irl_robust": ("mce_irl", "robust", "one_state"),
}
BUILT = {"map": MAPPlanner, "robust": RobustPlanner}
register_configs()


def _compose(*overrides: str, hydra: bool = False):
    GlobalHydra.instance().clear()
    try:
        with initialize(config_path="../../conf", version_base="1.3"):
            return compose(
                config_name="train", overrides=list(overrides), return_hydra_config=hydra
            )
    finally:
        GlobalHydra.instance().clear()


def test_sweep_lists_every_row_once():
    cfg = _compose("experiment=fig2_structure", hydra=True)
    swept = cfg.hydra.sweeper.params["+fig2_row"].split(",")
    assert (
        sorted(swept)
        == sorted(ROWS)
        == sorted(p.stem for p in (ROOT / "conf/fig2_row").glob("*.yaml"))
    )


@pytest.mark.parametrize("row", sorted(ROWS))
def test_row_composes_to_its_method_planner_and_label(row):
    typed = OmegaConf.to_object(_compose("experiment=fig2_structure", f"+fig2_row={row}"))
    assert isinstance(typed, TrainConfig)
    method, planner, policy_set = ROWS[row]
    assert (typed.method.name, typed.planner.name, typed.method.policy_set, typed.label) == (
        method,
        planner,
        policy_set,
        row,
    )
    assert typed.evaluate_after and typed.env.name == "gridworld"
    env = check_config(typed)
    built = build_planner(env, typed)
    assert isinstance(built, BUILT.get(planner, AlphaExpansionPlanner))


@pytest.mark.slow
def test_reduced_multirun_then_compare_has_every_row(tmp_path):
    sweep = tmp_path / "sweep"
    env = {**os.environ, "HYDRA_FULL_ERROR": "1", "PYTHONWARNINGS": "ignore"}
    res = subprocess.run(
        [
            sys.executable,
            "train.py",
            "-m",
            "experiment=fig2_structure",
            "hydra/launcher=joblib",
            "hydra.launcher.n_jobs=2",
            "logger=none",
            "trainer.max_iter=2",
            "trainer.check_separable=false",
            "trainer.progress=false",
            "env.eval.noise_levels=[0.0,0.5]",
            "env.eval.noise_draws=2",
            "env.eval.num_trials=400",
            "env.eval.maps=[test1]",
            "env.eval.figure_noise_levels=[0.5]",
            f"hydra.sweep.dir={sweep}",
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    for i, row in enumerate(ROWS):
        recs = json.loads((sweep / f"{i}_{row}" / "results.json").read_text())["records"]
        assert {r["method"] for r in recs} == {row}
    saved = OmegaConf.load(sweep / "3_sal_planned_map" / ".hydra" / "config.yaml")
    assert saved.planner.name == "map" and saved.method.policy_set == "one_state+planned"
    header = next(
        line
        for line in compare([sweep], compare_planners=True)["md"].read_text().splitlines()
        if line.startswith("| noise |")
    )
    assert [c.strip() for c in header.split("|")[2:-1]] == [f"test1 / {r}" for r in ROWS]
