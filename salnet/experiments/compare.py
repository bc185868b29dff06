"""Aggregates evaluation results of several methods into one plot and one table (Fig. 2(e, f)).

``python -m salnet.experiments.compare DIR [DIR ...] [--out OUT]`` finds every ``results.json``
under the given folders (e.g. the multirun folder of ``python train.py -m experiment=fig2``),
and writes to ``OUT`` (default: the first folder):

* ``comparison.png``: one axes per test map, one line per method, error bars as in
  :func:`salnet.experiments.gridworld.error_bar`;
* ``comparison.csv``: one row per (method, map, noise) with every statistic;
* ``comparison.md``: a markdown table, rows noise levels, columns map x method,
  ``mean ± error bar``, followed by the paired differences of :func:`paired_differences`.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from salnet.experiments.gridworld import error_bar, noise_curve_figure

logger = logging.getLogger(__name__)

__all__ = [
    "CSV_FIELDS", "collect_results", "compare", "markdown_table", "paired_differences",
    "paired_table", "write_csv",
]

CSV_FIELDS = (
    "method", "map", "noise", "mean", "stderr", "stderr_draws", "exact", "exact_stderr_draws",
    "plan_seconds", "num_trials", "noise_draws", "edge_weights_clipped",
)


def collect_results(folders: Iterable[str | Path]) -> list[dict[str, Any]]:
    """All records of every ``results.json`` under ``folders`` (recursively), in path order.

    Raises:
        FileNotFoundError: if a folder does not exist or none holds a ``results.json``.
    """
    records: list[dict[str, Any]] = []
    files: list[Path] = []
    for folder in folders:
        folder = Path(folder)
        if not folder.exists():
            raise FileNotFoundError(f"compare: no such folder {str(folder)!r}")
        files += sorted(folder.rglob("results.json")) if folder.is_dir() else [folder]
    if not files:
        raise FileNotFoundError(f"compare: no results.json under {[str(f) for f in folders]}")
    for f in files:
        data = json.loads(f.read_text())
        records += data["records"] if isinstance(data, dict) else data
        logger.info("compare: read %s", f)
    return records


def write_csv(path: str | Path, records: Sequence[dict[str, Any]]) -> Path:
    """Writes records with :data:`CSV_FIELDS` columns (missing values left empty)."""
    path = Path(path)
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=CSV_FIELDS, extrasaction="ignore")
        w.writeheader()
        for r in records:
            w.writerow(r)
    return path


def markdown_table(records: Sequence[dict[str, Any]], *, value: str = "mean") -> str:
    """Rows: noise level; columns: ``map / method``; cells ``value ± error bar``."""
    cols = list(dict.fromkeys((r["map"], r["method"]) for r in records))
    levels = sorted({r["noise"] for r in records})
    cell = {(r["map"], r["method"], r["noise"]): r for r in records}
    head = "| noise | " + " | ".join(f"{m} / {meth}" for m, meth in cols) + " |"
    sep = "|---:|" + "---:|" * len(cols)
    lines = [head, sep]
    for p in levels:
        row = [f"{100 * p:.0f}%"]
        for m, meth in cols:
            r = cell.get((m, meth, p))
            row.append("" if r is None else f"{r[value]:.3f} ± {error_bar(r):.3f}")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def paired_differences(records: Sequence[dict[str, Any]], reference: str = "sal"
                       ) -> list[dict[str, Any]]:
    """``reference`` minus each other method, paired over the common noise draws.

    With one seed every method sees the same noise map and trials at draw ``d`` of a
    (map, level), so ``diff_d = mean_ref,d - mean_other,d`` removes the between-draw spread that
    dominates unpaired error bars. Returns one row per (method, map, noise) with ``diff`` (mean
    of ``diff_d``) and ``se`` (``std(diff_d, ddof=1) / sqrt(D)``; ``nan`` for one draw). Records
    without ``draw_means`` (older results) or with different draw counts are skipped.
    """
    import numpy as np

    cell = {(r["method"], r["map"], r["noise"]): r for r in records if r.get("draw_means")}
    out = []
    for (meth, m, p), r in sorted(cell.items(), key=lambda kv: (kv[0][1], kv[0][0], kv[0][2])):
        ref = cell.get((reference, m, p))
        if meth == reference or ref is None or len(ref["draw_means"]) != len(r["draw_means"]):
            continue
        d = np.asarray(ref["draw_means"]) - np.asarray(r["draw_means"])
        se = float(d.std(ddof=1) / np.sqrt(len(d))) if len(d) > 1 else float("nan")
        out.append({"reference": reference, "method": meth, "map": m, "noise": p,
                    "diff": float(d.mean()), "se": se, "draws": len(d)})
    return out


def paired_table(diffs: Sequence[dict[str, Any]], *, high_noise: float = 0.6) -> str:
    """Markdown: per (map, method) the paired difference at every level and averaged over the
    levels ``>= high_noise`` (independent draws per level, so SEs add in quadrature)."""
    import math

    if not diffs:
        return ""
    ref = diffs[0]["reference"]
    levels = sorted({d["noise"] for d in diffs})
    keys = list(dict.fromkeys((d["map"], d["method"]) for d in diffs))
    cell = {(d["map"], d["method"], d["noise"]): d for d in diffs}
    head = (f"| map | {ref} minus | " + " | ".join(f"{100 * p:.0f}%" for p in levels)
            + f" | mean over >= {100 * high_noise:.0f}% |")
    lines = [head, "|---|---|" + "---:|" * (len(levels) + 1)]
    for m, meth in keys:
        row = [m, meth]
        for p in levels:
            d = cell.get((m, meth, p))
            row.append("" if d is None else f"{d['diff']:+.3f} ± {d['se']:.3f}")
        hi = [cell[(m, meth, p)] for p in levels if p >= high_noise - 1e-12 and (m, meth, p) in cell]
        if hi:
            mean = sum(d["diff"] for d in hi) / len(hi)
            se = math.sqrt(sum(d["se"] ** 2 for d in hi)) / len(hi)
            row.append(f"**{mean:+.3f} ± {se:.3f}**")
        else:
            row.append("")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def compare(folders: Sequence[str | Path], out: str | Path | None = None) -> dict[str, Path]:
    """Writes ``comparison.{png,csv,md}`` for the results under ``folders``; returns the paths."""
    records = collect_results(folders)
    out_dir = Path(out if out is not None else folders[0])
    if out_dir.is_file():
        out_dir = out_dir.parent
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {
        "png": out_dir / "comparison.png",
        "csv": write_csv(out_dir / "comparison.csv", records),
        "md": out_dir / "comparison.md",
    }
    noise_curve_figure(records).savefig(paths["png"], dpi=120)
    diffs = paired_differences(records)
    paired = paired_table(diffs)
    paths["md"].write_text(
        "Average true reward (mean ± SE; between-draw SE when there are several noise draws)\n\n"
        + markdown_table(records)
        + ("\nPaired differences over the common noise draws (mean ± paired SE)\n\n" + paired
           if paired else "")
    )
    return paths


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("folders", nargs="+", help="folders searched for results.json")
    parser.add_argument("--out", default=None, help="output folder (default: the first folder)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    for kind, path in compare(args.folders, args.out).items():
        print(f"{kind}: {path}")


if __name__ == "__main__":
    main()
