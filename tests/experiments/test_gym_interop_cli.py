"""seals ids through ``train.py env=gym`` and gym sweeps through ``salnet.experiments.compare``."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
from hydra_helpers import ROOT, compose_config
from omegaconf import OmegaConf

gym = pytest.importorskip("gymnasium")
pytest.importorskip("seals")

FAST = ["logger=none", "env.eval.episodes=400", "trainer.progress=false"]


def _seals_return(env, policy: np.ndarray) -> float:
    """Exact finite-horizon return of a stationary policy from seals' own arrays (numpy)."""
    T, R, d = env.transition_matrix, env.reward_matrix, env.initial_state_dist.copy()
    S = len(d)
    total = 0.0
    for _ in range(env.horizon):
        total += d @ R[np.arange(S)] if R.ndim == 1 else d @ R[np.arange(S), policy]
        d = d @ T[np.arange(S), policy]
    return float(total)


def test_a_seals_id_trains_and_evaluates_end_to_end(entry, tmp_path):
    import salnet
    from salnet.envs.gym import from_seals

    train, _ = entry
    cfg = OmegaConf.to_object(
        compose_config(
            "train",
            [
                "env=gym",
                "env.id=seals/CliffWorld7x4-v0",
                "method=sal",
                "evaluate_after=true",
                *FAST,
            ],
        )
    )
    metrics = train.train(cfg, tmp_path / "t")
    results = json.loads((tmp_path / "t" / "results.json").read_text())
    assert results["horizon"] == 9  # seals' own horizon
    r, expert = results["returns"]["sal"], results["expert"]
    assert abs(r["exact"] - r["rollout_mean"]) <= 4 * r["rollout_stderr"]  # seals' own step
    # the expert's exact return, recomputed from seals' raw matrices without salnet's MDP
    u = gym.make("seals/CliffWorld7x4-v0").unwrapped
    task = from_seals(u)
    assert task.mdp.num_edges == 4 * 6 + 7 * 3  # CliffWorld's grid (graph=auto)
    policy = salnet.solve(task.mdp, task.reward).policy.numpy()
    assert expert["exact"] == pytest.approx(_seals_return(u, policy), abs=1e-9)
    assert r["exact"] >= expert["exact"] - 1e-9  # SAL's plan is as good as the expert here
    assert metrics["feature_names"] == ["reward=-1", "reward=-10", "reward=10"]
    assert metrics["reward_weights"][0] == -1.0  # the first outcome pinned, as for toy_text


def test_recorded_episodes_and_observation_features_on_a_seals_pomdp(entry, tmp_path):
    train, _ = entry
    cfg = OmegaConf.to_object(
        compose_config(
            "train",
            [
                "env=gym",
                "env.id=seals/Random-v0",
                "env.features=observation",
                "env.pin_first_outcome=false",
                "env.demonstrations=episodes",
                "env.episodes=10",
                "method=maxent",
                "evaluate_after=true",
                *FAST,
            ],
        )
    )
    metrics = train.train(cfg, tmp_path / "t")
    assert metrics["demonstrated_states"] > 3  # episodes played through seals' step
    r = json.loads((tmp_path / "t" / "results.json").read_text())["returns"]["maxent"]
    assert abs(r["exact"] - r["rollout_mean"]) <= 4 * r["rollout_stderr"]


@pytest.mark.parametrize(
    "overrides, match",
    [
        (["env.id=seals/CliffWorld-v0"], r"env.id: gymnasium cannot make 'seals/CliffWorld-v0'"),
        (["env.id=seals/Random-v0", "env.graph=grid"], "graph: 'grid' needs a grid-shaped"),
        (["env.id=FrozenLake-v1", "env.features=observation"], "env.features: 'observation'"),
        (["env.id=seals/CartPole-v0"], "is not a tabular environment"),
    ],
)
def test_bad_seals_settings_fail_at_start_up(entry, tmp_path, overrides, match):
    train, _ = entry
    cfg = OmegaConf.to_object(compose_config("train", ["env=gym", *overrides, *FAST]))
    with pytest.raises(ValueError, match=match):
        train.train(cfg, tmp_path / "t")


def test_compare_reads_a_gym_sweep(tmp_path):
    from salnet.experiments.compare import collect_results, compare

    sweep = tmp_path / "sweep"
    env = {
        **os.environ,
        "HYDRA_FULL_ERROR": "1",
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    res = subprocess.run(
        [
            sys.executable,
            "train.py",
            "-m",
            "env=gym",
            "env.id=FrozenLake-v1",
            "method=sal,maxent",
            "evaluate_after=true",
            "logger=none",
            "env.eval.episodes=200",
            "trainer.progress=false",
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
    paths = compare([sweep])
    records = collect_results([sweep])
    cells = {(r["method"], r["map"]): r for r in records}
    assert set(cells) == {(m, "FrozenLake-v1") for m in ("sal", "maxent", "expert")}
    for job in sorted(p for p in sweep.iterdir() if (p / "results.json").is_file()):
        data = json.loads((job / "results.json").read_text())
        for method, r in data["returns"].items():
            assert cells[(method, "FrozenLake-v1")]["exact"] == r["exact"]
            assert cells[(method, "FrozenLake-v1")]["mean"] == r["rollout_mean"]
        assert cells[("expert", "FrozenLake-v1")]["exact"] == data["expert"]["exact"]
    md = paths["md"].read_text()
    assert "FrozenLake-v1 / sal" in md and "FrozenLake-v1 / expert" in md and "Exact" in md
    assert paths["csv"].read_text().count("FrozenLake-v1") == 3
    # one map evaluated over another horizon is refused, not compared
    other = tmp_path / "other" / "job"
    shutil.copytree(next(p for p in sweep.iterdir() if p.name.endswith("maxent")), other)
    data = json.loads((other / "results.json").read_text())
    for r in data["records"]:
        r["horizon"], r["method"] = 50, "mce_irl" if r["method"] != "expert" else "expert"
    (other / "results.json").write_text(json.dumps(data))
    with pytest.raises(ValueError, match="over horizon 50"):
        collect_results([sweep, tmp_path / "other"])
