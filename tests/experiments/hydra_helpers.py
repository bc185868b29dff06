"""Helpers for the entry-point tests (a plain module: conftest names can collide; the fixtures
of ``conftest.py`` hand these out).

* :data:`SMOKE_TRAIN` / :data:`SMOKE_EVAL`: the smoke config, overrides for a training run of
  seconds (3 L-BFGS iterations, no separability LP, no bars, no logger) and a Fig. 2 protocol
  of seconds (test1, levels 0 and 0.5, 2 draws of 200 trials);
* :func:`compose_config` / :func:`typed_config`: ``conf/<name>.yaml`` composed (and converted
  to its dataclass, which validates it);
* :func:`run_script`: ``python <script> ...`` in a subprocess from the repository root.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from hydra import compose, initialize
from hydra.core.global_hydra import GlobalHydra
from omegaconf import DictConfig, OmegaConf

ROOT = Path(__file__).resolve().parents[2]

#: a training run of seconds.
SMOKE_TRAIN = (
    "trainer.max_iter=3",
    "trainer.check_separable=false",
    "trainer.progress=false",
    "logger=none",
)
#: a gridworld evaluation of seconds.
SMOKE_EVAL = (
    "env.eval.noise_levels=[0.0,0.5]",
    "env.eval.noise_draws=2",
    "env.eval.num_trials=400",
    "env.eval.maps=[test1]",
    "env.eval.figure_noise_levels=[]",
)
#: the environment of the scripts run by :func:`run_script`: full Hydra tracebacks, no warnings.
SCRIPT_ENV = {**os.environ, "HYDRA_FULL_ERROR": "1", "PYTHONWARNINGS": "ignore"}


def compose_config(name: str, overrides: list[str] | tuple[str, ...]) -> DictConfig:
    """``conf/<name>.yaml`` composed with ``overrides`` (Hydra's global state reset around it)."""
    GlobalHydra.instance().clear()
    try:
        with initialize(config_path="../../conf", version_base="1.3"):
            return compose(config_name=name, overrides=list(overrides))
    finally:
        GlobalHydra.instance().clear()


def typed_config(name: str, overrides: list[str] | tuple[str, ...]) -> Any:
    """:func:`compose_config` converted to its dataclass (``TrainConfig`` / ``EvaluateConfig``),
    which checks every value (a bad one raises ``ValueError`` here). The schemas are registered
    first (what importing ``train.py`` does)."""
    from salnet.experiments.schema import register_configs

    register_configs()
    return OmegaConf.to_object(compose_config(name, overrides))


def run_script(
    *args: str,
    cwd: Path = ROOT,
    timeout: float = 300,
    check: bool = False,
    env: dict[str, str] | None = None,
) -> subprocess.CompletedProcess[str]:
    """``python *args`` (e.g. ``"train.py", "method=maxent"``) from ``cwd``, output captured;
    ``check``: assert exit status 0 (showing the end of stderr otherwise)."""
    res = subprocess.run(
        [sys.executable, *args],
        cwd=cwd,
        env=SCRIPT_ENV if env is None else env,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )
    if check:
        assert res.returncode == 0, res.stderr[-3000:]
    return res
