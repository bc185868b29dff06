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

__all__ = ["RESULTS", "interleaved_medians", "machine_info", "machine_line", "write_results"]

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


def write_results(name: str, data: dict[str, Any], markdown: str) -> tuple[Path, Path]:
    """Writes ``bench/results/<name>.json`` and ``<name>.md``; returns both paths."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    js, md = RESULTS / f"{name}.json", RESULTS / f"{name}.md"
    js.write_text(json.dumps(data, indent=2) + "\n")
    md.write_text(markdown)
    return js, md
