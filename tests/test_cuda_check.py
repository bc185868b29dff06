"""bench/cuda_check.py: without CUDA it says so, writes nothing and exits 0; its per-device fit
runs (here on the CPU, the code path the GPU run takes with device="cpu")."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]


def _load():
    spec = importlib.util.spec_from_file_location("cuda_check", ROOT / "bench" / "cuda_check.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_without_cuda_it_says_so_and_writes_nothing(monkeypatch, capsys, tmp_path):
    cc = _load()
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    written = []
    monkeypatch.setattr(cc, "write_results", lambda *a, **k: written.append(a))
    assert cc.main([]) == 0
    out = capsys.readouterr().out
    assert "CUDA is not available" in out and "not written" in out
    assert written == []


def test_a_case_runs_on_the_cpu():
    """``run_case`` (what the GPU run calls per device) on the CPU, a few iterations: the first
    evaluation's gradient has one entry per parameter, the fit lowers the objective and returns
    the reward and edge weights of the training map."""
    cc = _load()
    name, layout, mlp, _ = cc._cases()[1]
    assert name == "10x25 MLP" and mlp
    out = cc.run_case(layout, mlp, 3, "cpu")
    assert out["first"][1].numel() == (2 * 32 + 32 + 32 + 1) + (4 + 4 + 4 + 1)
    assert out["objective"] < out["first"][0] and out["iterations"] <= 3
    assert out["reward"].shape == (1000,) and out["edge"].numel() > 0
    assert cc._rel(out["reward"], out["reward"]) == 0.0
    lin = cc.run_case(*cc._cases()[0][1:3], 3, "cpu")
    assert lin["first"][1].numel() == 3 and lin["reward"].shape == (1000,)
