"""Shared by the timing benchmarks: machine record (from :mod:`salnet.experiments.studies.common`),
interleaved timing, results."""

from __future__ import annotations

import json
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from salnet.experiments.studies.common import machine_info, machine_line

__all__ = [
    "RESULTS",
    "interleaved_medians",
    "interleaved_times",
    "machine_info",
    "machine_line",
    "paired_ratio",
    "write_results",
]

RESULTS = Path(__file__).resolve().parent / "results"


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


def interleaved_times(
    fns: dict[str, Callable[[], Any]], repeats: int, *, clock: str = "cpu"
) -> tuple[dict[str, list[float]], dict[str, Any]]:
    """All per-round seconds of each function (timed in turn, as :func:`interleaved_medians`,
    after one warm-up call each) and each function's last result."""
    timer = {"cpu": time.process_time, "wall": time.perf_counter}[clock]
    last = {name: fn() for name, fn in fns.items()}
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(max(1, repeats)):
        for name, fn in fns.items():
            t = timer()
            last[name] = fn()
            times[name].append(timer() - t)
    return times, last


def paired_ratio(num: list[float], den: list[float]) -> dict[str, float]:
    """Median and interquartile range of the per-round ratios ``num[i] / den[i]`` (the rounds of
    :func:`interleaved_times`: both timed back to back, so a load change hits both alike), and
    the ratio of the medians."""
    import numpy as np

    r = np.asarray(num, dtype=float) / np.asarray(den, dtype=float)
    q25, q50, q75 = np.percentile(r, [25, 50, 75])
    return {
        "median": float(q50),
        "q25": float(q25),
        "q75": float(q75),
        "of_medians": float(statistics.median(num) / statistics.median(den)),
        "rounds": len(r),
    }


def write_results(name: str, data: dict[str, Any], markdown: str) -> tuple[Path, Path]:
    """Writes ``bench/results/<name>.json`` and ``<name>.md``; returns both paths."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    js, md = RESULTS / f"{name}.json", RESULTS / f"{name}.md"
    js.write_text(json.dumps(data, indent=2) + "\n")
    md.write_text(markdown)
    return js, md
