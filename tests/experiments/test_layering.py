"""The done-criterion of issue 17 for every env plug-in: following the Hydra ``cfg`` from
``train.py`` through the plug-in's calls climbs back up to an already-visited module at most 8
times.

How it is counted (:func:`trace_cfg_path`): ``python train.py env=<plug-in>`` (the smoke config)
runs in-process under ``sys.setprofile`` from the moment ``main()`` is entered. Every call made
*by* code that holds the config (``train.py`` and ``salnet.experiments.*``, the plug-in
packages ``salnet.experiments.gridworld`` / ``salnet.experiments.grasp`` counted as one module
each) *into another salnet module* is a hop. A **stop** is each distinct hop, counted once
(at module granularity: ``(calling module, called module)``, so loops and repeated calls of one
hop count once); a **climb** is a stop into a module the path has already visited (as caller
or callee).
``python tests/experiments/test_layering.py [gridworld|grasp|gym] [--functions]`` prints the
path; ``--functions`` counts hops per calling *function* instead (finer, and it grows with every
helper a module is split into).

Measured (issue 17; module / function counts): main at c9dd7d6 24 stops, 8 climbs / 35, 19;
main at 8c225a6 (learn17 merged) 24, 7 / 35, 18; with the gridworld package, configs that check
themselves and the task built once, 23, 6 / 39, 22 (by function it grows: the checks now run
in the config dataclasses, one hop per class, and each helper counts). The issue's own 38 stops
/ 15 climbs were counted by hand. After the grasp package, the declarative
``ExperimentEnv.method_hints`` (grasp no longer overrides the method check), one config ->
learner mapping (``schema.learn_settings``) and ``method.restarts`` checked once (by its
config class): grasp 24 stops, 8 climbs (9 before); gym 23, 7 (8); gridworld 22, 5 (6).
With config modules on grasp (issue 16, the one builder ``salnet.learning.modules.
learner_modules``, called by the plug-ins next to ``learn``): grasp 25, 8; gridworld 23, 5.
"""

from __future__ import annotations

import logging
import runpy
import sys
from pathlib import Path
from types import FrameType
from typing import Any

import pytest
from hydra.core.global_hydra import GlobalHydra
from hydra_helpers import ROOT, SMOKE_TRAIN

PLUGIN_PACKAGES = ("salnet.experiments.gridworld", "salnet.experiments.grasp")
MAX_CLIMBS = 8


def _module(frame: FrameType) -> str:
    name = str(frame.f_globals.get("__name__", ""))
    for package in PLUGIN_PACKAGES:
        if name.startswith(package + "."):
            return package
    return name


def _holds_cfg(module: str) -> bool:
    return module == "__main__" or module.startswith("salnet.experiments")


def trace_cfg_path(
    overrides: list[str], run_dir: Path, *, functions: bool = False
) -> dict[tuple[str, ...], bool]:
    """``{hop: is_climb}`` in first-visit order for ``python train.py *overrides`` (module
    docstring); ``functions``: hops keyed by the calling function too."""
    hops: dict[tuple[str, ...], bool] = {}
    visited: set[str] = set()
    started = False

    def profile(frame: FrameType, event: str, arg: Any) -> None:
        nonlocal started
        del arg
        if event != "call":
            return
        if not started:
            started = frame.f_code.co_name == "main" and frame.f_globals["__name__"] == "__main__"
            return
        callee, back = _module(frame), frame.f_back
        if back is None or not callee.startswith("salnet"):
            return
        caller = _module(back)
        if caller == callee or not _holds_cfg(caller):
            return
        hop = (caller, back.f_code.co_qualname, callee) if functions else (caller, callee)
        if hop not in hops:
            hops[hop] = callee in visited
            visited.update((caller, callee))

    argv, root = sys.argv, logging.getLogger()
    handlers, level = list(root.handlers), root.level  # Hydra's job logging replaces them
    sys.argv = ["train.py", *overrides, f"hydra.run.dir={run_dir}"]
    GlobalHydra.instance().clear()
    sys.setprofile(profile)
    try:
        runpy.run_path(str(ROOT / "train.py"), run_name="__main__")
    except SystemExit as exc:
        if exc.code not in (0, None):
            raise
    finally:
        sys.setprofile(None)
        sys.argv = argv
        GlobalHydra.instance().clear()
        for h in root.handlers[:]:
            if h not in handlers:
                root.removeHandler(h)
                h.close()
        for h in handlers:
            if h not in root.handlers:
                root.addHandler(h)
        root.setLevel(level)
    return hops


#: each plug-in's smoke training run (grasp: a 150-point cloud; gym: FrozenLake 4x4).
PLUGIN_RUNS = {
    "gridworld": ["env=gridworld"],
    "grasp": ["env=grasp", "env.n_points=150"],
    "gym": ["env=gym", "env.id=FrozenLake-v1"],
}


@pytest.mark.parametrize("plugin", sorted(PLUGIN_RUNS))
def test_cfg_path_climbs_back_at_most_8_times(plugin, tmp_path, monkeypatch):
    if plugin == "gym":
        pytest.importorskip("gymnasium")
    monkeypatch.syspath_prepend(str(ROOT))
    monkeypatch.chdir(ROOT)
    hops = trace_cfg_path([*PLUGIN_RUNS[plugin], *SMOKE_TRAIN], tmp_path / "run")
    assert (tmp_path / "run" / "manifest.json").is_file()  # the run itself went through
    assert any(h[-1] == "salnet.api" for h in hops)  # and reached the learner
    climbs = [h for h, climb in hops.items() if climb]
    assert len(climbs) <= MAX_CLIMBS, climbs


if __name__ == "__main__":
    import tempfile

    sys.path.insert(0, str(ROOT))
    by_function = "--functions" in sys.argv
    name = next((a for a in sys.argv[1:] if a in PLUGIN_RUNS), "gridworld")
    with tempfile.TemporaryDirectory() as tmp:
        found = trace_cfg_path(
            [*PLUGIN_RUNS[name], *SMOKE_TRAIN], Path(tmp) / "run", functions=by_function
        )
    for hop, climb in found.items():
        print("climb" if climb else "stop ", " -> ".join(hop))
    print(f"{len(found)} stops, {sum(found.values())} climbs")
