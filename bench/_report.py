"""Shared by bench_planning.py and bench_mrf.py: machine record, interleaved timing, results."""

from __future__ import annotations

import json
import os
import platform
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parent / "results"


def machine_info() -> dict[str, Any]:
    """Platform, CPU, thread settings and library versions of this process."""
    import maxflow
    import numpy as np
    import scipy
    import torch

    try:
        from threadpoolctl import threadpool_info

        blas = [(i.get("internal_api"), i.get("num_threads")) for i in threadpool_info()]
    except ImportError:  # pragma: no cover - threadpoolctl is in the venv
        blas = []
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "blas_threads": blas,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "torch": torch.__version__,
        "pymaxflow": getattr(maxflow, "__version__", "?"),
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
    }


def interleaved_medians(
    fns: dict[str, Callable[[], Any]], repeats: int, *, clock: str = "cpu"
) -> dict[str, float]:
    """Median seconds of each function, timed in turn ``repeats`` times after one warm-up each.

    Alternating the methods makes a load change on a shared machine hit all of them alike.
    ``clock="cpu"`` (default) measures this process's CPU time (``time.process_time``), which
    other processes competing for the cores disturb far less than wall time; ``"wall"`` uses
    ``time.perf_counter``. Everything here is single-threaded, so the two agree when idle.
    """
    timer = {"cpu": time.process_time, "wall": time.perf_counter}[clock]
    for fn in fns.values():
        fn()
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(max(1, repeats)):
        for name, fn in fns.items():
            t = timer()
            fn()
            times[name].append(timer() - t)
    return {name: statistics.median(ts) for name, ts in times.items()}


def write_results(name: str, data: dict[str, Any], markdown: str) -> tuple[Path, Path]:
    """Writes ``bench/results/<name>.json`` and ``<name>.md``; returns both paths."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    js, md = RESULTS / f"{name}.json", RESULTS / f"{name}.md"
    js.write_text(json.dumps(data, indent=2) + "\n")
    md.write_text(markdown)
    return js, md


def machine_line(info: dict[str, Any]) -> str:
    return (
        f"{info['processor']}, {info['cpu_count']} CPU(s), torch threads "
        f"{info['torch_threads']}, BLAS {info['blas_threads']}; {info['platform']}; "
        f"numpy {info['numpy']}, torch {info['torch']}, PyMaxflow {info['pymaxflow']}; "
        f"{info['date']}"
    )
