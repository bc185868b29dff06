"""The studies of salnet.experiments.studies (issue 17 item 3): importable without the optional
ecosystems, options that reject bad values naming the field, command lines that parse, the
README's study commands, and one small study run end to end into ``tmp_path``."""

from __future__ import annotations

import importlib
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from salnet.experiments.studies import STUDIES

ROOT = Path(__file__).resolve().parents[2]


def test_every_study_imports_without_gymnasium():
    code = (
        "import sys; sys.modules['gymnasium'] = None; sys.modules['seals'] = None\n"
        "import importlib, salnet.experiments.studies as s\n"
        "for n in s.STUDIES: importlib.import_module('salnet.experiments.studies.' + n)\n"
        "print('ok')"
    )
    res = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=False
    )
    assert res.returncode == 0 and res.stdout.strip() == "ok", res.stderr[-2000:]


@pytest.mark.parametrize("name", STUDIES)
def test_every_study_has_options_run_write_and_main(name):
    mod = importlib.import_module(f"salnet.experiments.studies.{name}")
    assert callable(mod.run) and callable(mod.write) and callable(mod.main)
    with pytest.raises(SystemExit) as exc:
        mod.main(["--help"])
    assert exc.value.code == 0


@pytest.mark.parametrize(
    ("module", "options", "kwargs", "match"),
    [
        ("structure_benefit", "StructureBenefitOptions", {"envs": ["nope"]}, "envs: unknown"),
        ("structure_benefit", "StructureBenefitOptions", {"draws": 0}, "draws: expected an"),
        ("structure_benefit", "StructureBenefitOptions", {"l2": 0.0}, "l2: expected a finite"),
        ("fig2_reproduction", "Fig2Options", {"maps": []}, "maps: expected at least one"),
        ("fig2_reproduction", "Fig2Options", {"noise_levels": [1.5]}, "noise_levels: expected"),
        ("fig2_reproduction", "Fig2Options", {"num_trials": 3}, "num_trials: expected an"),
        ("robust_planning", "RobustPlanningOptions", {"val_draws": 0}, "val_draws: expected"),
        ("user_defaults", "UserDefaultsOptions", {"random": -1}, "random: expected an"),
        ("objectworld", "ObjectworldOptions", {"rows": "mlp:nope"}, "rows: unknown row"),
        ("objectworld", "ObjectworldOptions", {"conditions": "full"}, "conditions: expected"),
        ("gym_bridge", "GymBridgeOptions", {"episodes": 1}, "episodes: expected an"),
        ("mesh_face_labels", "MeshFaceLabelsOptions", {"seeds": 0}, "seeds: expected an"),
    ],
)
def test_options_reject_bad_values(module, options, kwargs, match):
    cls = getattr(importlib.import_module(f"salnet.experiments.studies.{module}"), options)
    with pytest.raises(ValueError, match=match):
        cls(**kwargs)


def test_structure_benefit_flags_map_onto_options():
    from salnet.experiments.studies.structure_benefit import parse_args

    opt = parse_args(["--envs", "grid, taxi", "--draws", "3", "--out", "x"])
    assert opt.envs == ["grid", "taxi"] and opt.n_draws == 3 and opt.out == Path("x")
    assert opt.argv == ["--envs", "grid, taxi", "--draws", "3", "--out", "x"]
    assert parse_args(["--quick"]).n_draws == 4 and parse_args([]).n_draws == 10


def test_readme_runs_the_studies_as_modules():
    readme = (ROOT / "README.md").read_text()
    named = set(re.findall(r"python -m salnet\.experiments\.studies\.(\w+)", readme))
    assert named and named <= set(STUDIES)
    # bench/ keeps timing scripts only; the README never runs a study from there
    scripts = set(re.findall(r"python bench/(\w+)\.py", readme))
    assert not scripts & set(STUDIES), scripts & set(STUDIES)
    assert all((ROOT / "bench" / f"{s}.py").is_file() for s in scripts)
    assert not any((ROOT / "bench" / f"{s}.py").exists() for s in STUDIES)


@pytest.mark.slow
def test_a_small_study_writes_the_records_it_returns(tmp_path):
    pytest.importorskip("embreex")
    from salnet.experiments.studies import mesh_face_labels as mfl

    options = mfl.MeshFaceLabelsOptions(seeds=1, n_points=200, out=tmp_path)
    rows = mfl.run(options)
    js, md = mfl.write(rows, options)
    assert json.loads(js.read_text()) == rows
    assert [r["family"] for r in rows] == ["mug", "pitcher", "pot", "bucket"]
    assert md.read_text().count("\n") == 2 + len(rows)


def test_structure_benefit_writes_a_grasp_only_result_without_a_figure(tmp_path):
    """``--envs grasp`` into an empty folder: JSON and Markdown, no (empty) PNG panel grid."""
    from salnet.experiments.studies.structure_benefit import StructureBenefitOptions, write

    grasp = {
        "kind": "grasp",
        "models": {"sal": {"learn_seconds": 1.0, "lambda": [0.5], "planned": {}}},
        "grasp_rows": [
            {
                "row": "SAL a2",
                "n": 4,
                "successes": 2,
                "rate": 0.5,
                "vs_maxent": 0.25,
                "vs_maxent_se": 0.25,
                "vs_greedy": 0.0,
                "vs_greedy_se": 0.0,
                "no_grasp": 1,
                "plan_seconds": 0.1,
                "same_grasp_as_greedy": 1.0,
            }
        ],
        "mcnemar_vs_maxent": [{"method": "SAL a2", "p_value": 1.0}],
        "protocol": {
            "clouds": 4,
            "full_protocol_clouds": 108,
            "objects_per_family": 1,
            "views_per_object": 1,
            "seed": 0,
            "train": "mug",
        },
        "seconds": 2.0,
    }
    options = StructureBenefitOptions(envs=["grasp"], out=tmp_path)
    results = {"command": "c", "envs": {"grasp": grasp}, "commands": {"grasp": "c"}, "seconds": 2}
    path = write(results, options)
    assert json.loads(path.read_text())["envs"]["grasp"]["grasp_rows"][0]["rate"] == 0.5
    assert "| SAL a2 | 2/4 = 0.500 |" in (tmp_path / "structure_benefit.md").read_text()
    assert not (tmp_path / "structure_benefit.png").exists()


def test_structure_benefit_robust_rows_use_the_envs_own_noise():
    """planner=robust rows of structure_benefit: one per learner, paired with its greedy row;
    the validation noise is the env's test noise on the training MDP (same draw for a seed)."""
    import numpy as np

    from salnet.experiments.studies.structure_benefit import (
        ROBUST_ROWS,
        ROWS,
        StudyNoise,
        grid_env,
    )

    labels = [r[0] for r in ROWS]
    for label, model, own in ROBUST_ROWS:
        assert (label, model, "robust") in ROWS and own in labels
    env = grid_env()
    noise = StudyNoise(env)
    a = noise.apply(env.train, 0.6, np.random.default_rng(3))
    b = env.copy(0.6, np.random.default_rng(3))
    assert np.array_equal(a.features.numpy(), b.features.numpy())
    assert not np.array_equal(a.features.numpy(), env.train.features.numpy())
    assert noise.features == (1,) and noise.settings()["levels"] == [0.4, 0.6, 0.8, 1.0]


def test_structure_benefit_noise_estimates_its_level():
    """The study's noise model gives planner=robust's adaptive plan an estimate (it used to
    have none and crashed the adaptive default): the noised fraction of the gridworld's free
    cells, 0 on the clean training map; toy_text: the noised safe states (gymnasium only)."""
    import numpy as np

    from salnet.envs.noise import GridworldNoise
    from salnet.experiments.studies.structure_benefit import StudyNoise, grid_env

    env = grid_env()
    noise = StudyNoise(env)
    assert noise.estimate_level(env.train, env.train) == 0.0
    for p in (0.4, 1.0):
        noised = noise.apply(env.train, p, np.random.default_rng(7))
        est = noise.estimate_level(noised, env.train)
        assert est == GridworldNoise().estimate_level(noised, env.train)
        assert abs(est - p) < 0.01
    pytest.importorskip("gymnasium")
    from salnet.experiments.studies.structure_benefit import gym_env

    lake = gym_env("FrozenLake-v1", "frozenlake4", is_slippery=True)
    lake_noise = StudyNoise(lake)
    safe = lake.notes["safe_states"]
    assert lake_noise.estimate_level(lake.train, lake.train) == 0.0
    for p in (0.5, 1.0):
        noised = lake_noise.apply(lake.train, p, np.random.default_rng(7))
        assert lake_noise.estimate_level(noised, lake.train) == round(p * safe) / safe
