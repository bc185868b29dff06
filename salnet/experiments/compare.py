"""Aggregates evaluation results of several methods into one plot and one table (Fig. 2(e, f)).

``python -m salnet.experiments.compare DIR [DIR ...] [--out OUT] [--allow-incomplete]
[--compare-planners]`` finds
every job folder under the given folders (e.g. the multirun folder of
``python train.py -m experiment=fig2``) and writes to ``OUT`` (default: the first folder):

* ``comparison.png``: one axes per test map, one line per method, error bars as in
  :func:`salnet.experiments.curves.error_bar`;
* ``comparison.csv``: one row per (method, map, noise) with every statistic;
* ``comparison.md``: a markdown table, rows noise levels, columns map x method,
  ``mean ± error bar``, followed by the paired differences of :func:`paired_differences`.

It refuses (``ValueError`` listing every problem) to build tables from a sweep that is not
whole: a job folder (one with Hydra's ``.hydra/``, a ``manifest.json`` or a ``results.json``)
without a finished manifest or without ``results.json`` (missing / interrupted job), two jobs
giving the same (method, map, noise) cell (duplicated runs), jobs evaluated with different
protocols (``protocol`` of ``results.json``: noise, trials, seed, ..., and the planner: name,
options and discount), and any unreadable ``results.json`` / ``manifest.json`` (named).
Gym sweeps (``train.py -m env=gym env.id=... method=sal,maxent evaluate_after=true``) are read
the same way: each job's ``records`` hold its method and the ``expert`` reference on the map
``env.id`` (with its ``make_kwargs``) at noise 0, ``mean`` the seeded ``env.step`` return and
``exact`` the exact one; the expert, written by every job of a map, is kept once (copies that
differ are refused as a protocol mismatch, and so are jobs of one map evaluated over different
horizons).
``--allow-incomplete`` turns the refusal into a loud warning and uses the complete, unique jobs
only; ``--compare-planners`` accepts jobs planned by different planners (e.g.
``experiment=fig2_structure``, whose labels tell them apart; each row names its planner).
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from salnet.experiments.curves import error_bar, noise_curve_figure
from salnet.experiments.runs import (
    CSV_FIELDS,
    EXPERT,
    PLANNER_KEYS,
    collect_results,
    expected_jobs,
    save_figure,
    write_records_csv,
    write_text,
)
from salnet.experiments.stats import standard_error

logger = logging.getLogger(__name__)

__all__ = [
    "CSV_FIELDS",
    "EXPERT",
    "PLANNER_KEYS",
    "collect_results",
    "compare",
    "expected_jobs",
    "markdown_table",
    "paired_differences",
    "paired_table",
    "write_csv",
]

# CSV_FIELDS, EXPERT, PLANNER_KEYS, collect_results and expected_jobs: sweep reading, in
# salnet.experiments.runs (shared with the env plug-ins); importable from here as before.


def write_csv(path: str | Path, records: Sequence[dict[str, Any]]) -> Path:
    """Writes records with :data:`CSV_FIELDS` columns (missing values left empty)."""
    return write_records_csv(path, records)


def markdown_table(
    records: Sequence[dict[str, Any]], *, value: str = "mean", errors: bool = True
) -> str:
    """Rows: noise level; columns: ``map / method``; cells ``value ± error bar`` (``value``
    alone without ``errors``, e.g. for the exact returns)."""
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
            if r is None or r.get(value) is None:
                row.append("")
            else:
                row.append(f"{r[value]:.3f}" + (f" ± {error_bar(r):.3f}" if errors else ""))
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def paired_differences(
    records: Sequence[dict[str, Any]], reference: str = "sal"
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
        se = standard_error(d)
        out.append(
            {
                "reference": reference,
                "method": meth,
                "map": m,
                "noise": p,
                "diff": float(d.mean()),
                "se": se,
                "draws": len(d),
            }
        )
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
    head = (
        f"| map | {ref} minus | "
        + " | ".join(f"{100 * p:.0f}%" for p in levels)
        + f" | mean over >= {100 * high_noise:.0f}% |"
    )
    lines = [head, "|---|---|" + "---:|" * (len(levels) + 1)]
    for m, meth in keys:
        row = [m, meth]
        for p in levels:
            d = cell.get((m, meth, p))
            row.append("" if d is None else f"{d['diff']:+.3f} ± {d['se']:.3f}")
        hi = [
            cell[(m, meth, p)] for p in levels if p >= high_noise - 1e-12 and (m, meth, p) in cell
        ]
        if hi:
            mean = sum(d["diff"] for d in hi) / len(hi)
            se = math.sqrt(sum(d["se"] ** 2 for d in hi)) / len(hi)
            row.append(f"**{mean:+.3f} ± {se:.3f}**")
        else:
            row.append("")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def _reference(records: Sequence[dict[str, Any]]) -> str:
    """The method the paired differences are taken against: ``sal``, else the first method whose
    name starts with ``sal`` (e.g. ``sal_paper``), else the first method."""
    methods = [str(m) for m in dict.fromkeys(r["method"] for r in records)]
    return next(
        (m for m in methods if m == "sal"),
        next((m for m in methods if m.startswith("sal")), methods[0]),
    )


def compare(
    folders: Sequence[str | Path],
    out: str | Path | None = None,
    *,
    allow_incomplete: bool = False,
    compare_planners: bool = False,
) -> dict[str, Path]:
    """Writes ``comparison.{png,csv,md}`` for the results under ``folders``; returns the paths.

    Raises:
        ValueError: for a sweep that is not whole or jobs of different protocols or planners
            (see :func:`collect_results`).
    """
    records = collect_results(
        folders, allow_incomplete=allow_incomplete, compare_planners=compare_planners
    )
    out_dir = Path(out if out is not None else folders[0])
    if out_dir.is_file():
        out_dir = out_dir.parent
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {
        "png": out_dir / "comparison.png",
        "csv": write_csv(out_dir / "comparison.csv", records),
        "md": out_dir / "comparison.md",
    }
    save_figure(noise_curve_figure(records), paths["png"], dpi=120)
    diffs = paired_differences(records, reference=_reference(records))
    paired = paired_table(diffs)
    gym = [r for r in records if r.get("horizon") is not None and r.get("exact") is not None]
    exact = (
        "\nExact expected return over each environment's horizon (env=gym; the table above is "
        "the mean of the seeded env.step episodes)\n\n"
        + markdown_table(gym, value="exact", errors=False)
        if gym
        else ""
    )
    write_text(
        paths["md"],
        "Average true reward (mean ± SE; between-draw SE when there are several noise draws)\n\n"
        + markdown_table(records)
        + exact
        + (
            "\nPaired differences over the common noise draws (mean ± paired SE)\n\n" + paired
            if paired
            else ""
        ),
    )
    return paths


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("folders", nargs="+", help="folders searched for results.json")
    parser.add_argument("--out", default=None, help="output folder (default: the first folder)")
    parser.add_argument(
        "--allow-incomplete",
        action="store_true",
        help="warn about missing / incomplete / duplicated jobs instead of failing",
    )
    parser.add_argument(
        "--compare-planners",
        action="store_true",
        help="accept jobs planned by different planners (their labels must differ)",
    )
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    try:
        paths = compare(
            args.folders,
            args.out,
            allow_incomplete=args.allow_incomplete,
            compare_planners=args.compare_planners,
        )
    except (ValueError, FileNotFoundError) as exc:
        raise SystemExit(str(exc)) from None
    for kind, path in paths.items():
        print(f"{kind}: {path}")


if __name__ == "__main__":
    main()
