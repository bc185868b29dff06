"""The README's examples and commands work as written (issue 10 point 7, issue 8 item 7):

* every ``python`` block runs, in order, in one namespace (the README's doctest);
* every ``train.py`` / ``evaluate.py`` command composes and passes the start-up validation;
* the short ones (gridworld training) run as scripts;
* the doctests of every public salnet docstring pass.
"""

from __future__ import annotations

import doctest
import importlib
import pkgutil
import re
import shlex
import subprocess
import sys
import types

import pytest
from hydra_helpers import ROOT, compose_config
from omegaconf import OmegaConf

import salnet
from salnet.experiments.runner import check_config

README = (ROOT / "README.md").read_text()
BLOCKS = re.findall(r"```(\w+)\n(.*?)```", README, flags=re.DOTALL)
PY = ".venv/bin/python "


def _commands() -> list[str]:
    out = []
    for lang, body in BLOCKS:
        if lang == "bash":
            out += [
                ln.split("  #")[0].strip()
                for ln in body.splitlines()
                if ln.startswith((PY + "train.py", PY + "evaluate.py"))
            ]
    inline = re.findall(r"`(\.venv/bin/python (?:train|evaluate)\.py[^`]*)`", README)
    return list(dict.fromkeys(out + inline))


COMMANDS = _commands()


def test_readme_python_blocks_run(entry, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    module = types.ModuleType("readme_examples")
    monkeypatch.setitem(sys.modules, module.__name__, module)
    blocks = [body for lang, body in BLOCKS if lang == "python"]
    assert len(blocks) >= 3
    for body in blocks:
        exec(compile(body, "README.md", "exec"), module.__dict__)  # noqa: S102 - README code
    # the README's plug-in example runs through train.py and evaluate.py's functions
    train, evaluate = entry
    cfg = OmegaConf.to_object(compose_config("train", ["env=chain", "logger=none"]))
    train.train(cfg, tmp_path / "t")
    ecfg = OmegaConf.to_object(
        compose_config(
            "evaluate",
            ["env=chain", "logger=none", f"checkpoint={tmp_path / 't' / 'checkpoint.pt'}"],
        )
    )
    returns = evaluate.evaluate(ecfg, tmp_path / "e")
    assert returns["sal"] == pytest.approx(
        (3 + 4 + 5) / 3
    )  # walk right: at the end from step 2 - s0


def test_readme_commands_are_found():
    assert len(COMMANDS) >= 10
    assert any("env=grasp" in c for c in COMMANDS) and any(
        "weights=sal_paper" in c for c in COMMANDS
    )
    assert not re.search(
        r"^python (train|evaluate)\.py", README, flags=re.MULTILINE
    )  # venv everywhere


def _export_mug(path, overrides) -> None:
    """A generated mug written in the units the command's ``mesh_options`` expect."""
    import numpy as np
    import trimesh

    from salnet.envs.grasp import make_object

    scale = next(
        (
            float(w.split("=", 1)[1])
            for w in overrides
            if w.startswith("env.eval.mesh_options.scale=")
        ),
        1.0,
    )
    up = next(
        (w.split("=", 1)[1] for w in overrides if w.startswith("env.eval.mesh_options.up_axis=")),
        "z",
    )
    mesh = make_object("mug", np.random.default_rng(0)).mesh.copy()
    if up == "y":  # file y up: rotate the z-up mug so that its +z becomes +y
        mesh.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    trimesh.Trimesh(mesh.vertices / scale, mesh.faces).export(path)


@pytest.mark.parametrize("command", COMMANDS)
def test_readme_command_composes_and_validates(command, tmp_path):
    words = shlex.split(re.sub(r"<[^>]+>", "PLACEHOLDER", command))[1:]  # <time>_<id>: yours
    script, overrides = words[0].removesuffix(".py"), [w for w in words[1:] if w != "-m"]
    overrides = [w for w in overrides if not w.startswith("hydra")]
    # files the command refers to by placeholder (your map, your mesh) are made up here
    for i, w in enumerate(overrides):
        if "my_map.txt" in w:
            (tmp_path / "my_map.txt").write_text((ROOT / "salnet/envs/maps/test1.txt").read_text())
            overrides[i] = w.replace("my_map.txt", str(tmp_path / "my_map.txt"))
        for mesh in re.findall(r"/path/to/([\w.]+\.obj)", w):  # your mesh: a mug, in its units
            overrides[i] = overrides[i].replace(f"/path/to/{mesh}", str(tmp_path / mesh))
            _export_mug(tmp_path / mesh, overrides)
    cfg = OmegaConf.to_object(compose_config(script, overrides))
    check_config(cfg)


SHORT = [
    c
    for c in COMMANDS
    if c.startswith(PY + "train.py") and "-m" not in c.split() and "env=grasp" not in c
]


@pytest.mark.slow
@pytest.mark.parametrize("command", SHORT)
def test_short_readme_commands_run(command, tmp_path):
    args = [
        sys.executable,
        *shlex.split(command)[1:],
        f"hydra.run.dir={tmp_path / 'run'}",
        "trainer.progress=false",
    ]
    res = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=300, check=False)
    assert res.returncode == 0, res.stderr[-3000:]
    assert f"outputs in {tmp_path / 'run'}" in res.stdout
    assert (tmp_path / "run" / "checkpoint.pt").is_file()


def _modules():
    for info in pkgutil.walk_packages(salnet.__path__, "salnet."):
        yield info.name


@pytest.mark.parametrize("name", sorted(_modules()))
def test_docstring_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0
