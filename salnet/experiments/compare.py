"""Aggregates evaluation results of several methods into one plot and one table (Fig. 2(e, f)).

``python -m salnet.experiments.compare DIR [DIR ...] [--out OUT] [--allow-incomplete]
[--compare-planners]`` finds
every job folder under the given folders (e.g. the multirun folder of
``python train.py -m experiment=fig2``) and writes to ``OUT`` (default: the first folder):

* ``comparison.png``: one axes per test map, one line per method, error bars as in
  :func:`salnet.experiments.gridworld.error_bar`;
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
import json
import logging
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from salnet.experiments import runs
from salnet.experiments.gridworld import error_bar, noise_curve_figure
from salnet.experiments.runs import save_figure, write_text
from salnet.experiments.stats import standard_error

logger = logging.getLogger(__name__)

__all__ = [
    "CSV_FIELDS",
    "collect_results",
    "compare",
    "markdown_table",
    "paired_differences",
    "paired_table",
    "write_csv",
]

#: the method name of the expert reference that ``env=gym`` jobs record next to each method.
EXPERT = "expert"

#: the ``protocol`` keys of the planner (jobs may differ in them with ``compare_planners``).
PLANNER_KEYS = ("planner", "planner_options", "planner_discount")

CSV_FIELDS = (
    "method",
    "planner",
    "map",
    "noise",
    "mean",
    "stderr",
    "stderr_draws",
    "exact",
    "exact_stderr_draws",
    "plan_seconds",
    "num_trials",
    "noise_draws",
    "edge_weights_clipped",
)


def _job_folders(folder: Path) -> list[Path]:
    if folder.is_file():
        return [folder.parent]
    marks = {p.parent for name in ("results.json", "manifest.json") for p in folder.rglob(name)}
    marks |= {p.parent for p in folder.rglob(".hydra") if p.is_dir()}
    return sorted(marks)


def expected_jobs(sweep_dir: str | Path) -> int | None:
    """How many jobs the Hydra multirun in ``sweep_dir`` launched (from its ``multirun.yaml``:
    the product of the choice counts of the sweep overrides); ``None`` if it cannot be told."""
    path = Path(sweep_dir) / "multirun.yaml"
    if not path.is_file():
        return None
    try:
        from hydra.core.override_parser.overrides_parser import OverridesParser
        from omegaconf import OmegaConf

        cfg = OmegaConf.load(path)
        merged = {
            k: f"{k}={v}" for k, v in (OmegaConf.select(cfg, "hydra.sweeper.params") or {}).items()
        }
        for text in OmegaConf.select(cfg, "hydra.overrides.task") or []:
            merged[text.split("=", 1)[0]] = text
        count = 1
        for o in OverridesParser.create().parse_overrides(list(merged.values())):
            if o.is_sweep_override():
                count *= len(list(o.sweep_string_iterator()))
        return count
    except Exception:  # noqa: BLE001 - an unusual sweeper: no count, no check
        return None


def _job_num(job: Path) -> int | None:
    try:
        from omegaconf import OmegaConf

        return int(OmegaConf.select(OmegaConf.load(job / ".hydra" / "hydra.yaml"), "hydra.job.num"))
    except Exception:  # noqa: BLE001 - not a Hydra job folder
        return None


def collect_results(
    folders: Iterable[str | Path], *, allow_incomplete: bool = False, compare_planners: bool = False
) -> list[dict[str, Any]]:
    """All records of every complete job under ``folders`` (recursively), in path order, each
    with the ``planner`` of its job's protocol.

    Jobs must share one protocol, the planner included (name, options, discount), unless
    ``compare_planners``, which lets them differ in the planner only.

    Raises:
        FileNotFoundError: if a folder does not exist or none holds a job.
        ValueError: listing missing / incomplete / duplicated jobs and unreadable files (unless
            ``allow_incomplete``, which logs them as a warning and skips those jobs).
    """
    from salnet.experiments.runs import read_manifest

    folders = [Path(f) for f in folders]
    jobs: list[Path] = []
    for folder in folders:
        if not folder.exists():
            raise FileNotFoundError(f"compare: no such folder {str(folder)!r}")
        jobs += _job_folders(folder)
    if not jobs:
        raise FileNotFoundError(
            f"compare: no job folders (results.json) under {[str(f) for f in folders]}"
        )
    problems: list[str] = []
    for folder in folders:  # jobs that never started leave no folder at all
        n = expected_jobs(folder)
        if n is not None:
            seen = {_job_num(j) for j in jobs if j.parent == folder}
            absent = sorted(set(range(n)) - seen)
            if absent:
                problems.append(
                    f"missing: jobs {absent} of the {n} in {folder} have no folder (never started)"
                )
    records: list[dict[str, Any]] = []
    owner: dict[tuple, Path] = {}
    expert_of: dict[tuple, dict] = {}
    horizon_of: dict[str, tuple[Any, Path]] = {}
    first_protocol: tuple[Path, dict] | None = None
    for job in jobs:
        try:
            manifest = read_manifest(job)
        except ValueError as exc:
            problems.append(f"unreadable: {exc}")
            continue
        result = job / "results.json"
        if not result.is_file():
            problems.append(f"missing: {job} has no results.json (interrupted or failed job)")
            continue
        if manifest is not None and manifest.get("status") != "finished":
            problems.append(f"incomplete: {job} (manifest status {manifest.get('status')!r})")
            continue
        data = None
        try:
            data = json.loads(result.read_text())
            recs = data["records"] if isinstance(data, dict) else data
            keys = [(r["method"], r["map"], r["noise"]) for r in recs]
        except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError) as exc:
            old_gym = isinstance(data, dict) and "returns" in data and "records" not in data
            hint = (
                "; an env=gym result written before compare read gym runs: re-evaluate it "
                "with evaluate.py"
                if old_gym
                else ""
            )
            problems.append(f"unreadable: {result} ({type(exc).__name__}: {exc}){hint}")
            continue
        protocol = data.get("protocol") if isinstance(data, dict) else None
        if protocol is not None:
            if first_protocol is None:
                first_protocol = (job, protocol)
            else:
                ref = first_protocol[1]
                diff = sorted(k for k in {*protocol, *ref} if protocol.get(k) != ref.get(k))
                planners = [k for k in diff if k in PLANNER_KEYS]
                if compare_planners:
                    diff = [k for k in diff if k not in PLANNER_KEYS]
                if diff and set(diff) <= set(PLANNER_KEYS):
                    problems.append(
                        f"mixed planners: {job} was planned with "
                        f"{ {k: protocol.get(k) for k in planners} }, {first_protocol[0]} with "
                        f"{ {k: ref.get(k) for k in planners} }; pass --compare-planners "
                        "(compare_planners=True) to put different planners side by side"
                    )
                    continue
                if diff:
                    problems.append(
                        f"mixed: {job} was evaluated with another protocol than "
                        f"{first_protocol[0]} (differs in {diff})"
                    )
                    continue
        other = next(
            (
                (r["map"], r["horizon"], horizon_of[r["map"]])
                for r in recs
                if r.get("horizon") is not None
                and horizon_of.get(r["map"], (r["horizon"],))[0] != r["horizon"]
            ),
            None,
        )
        if other is not None:
            problems.append(
                f"mixed: {job} evaluated {other[0]} over horizon {other[1]}, {other[2][1]} over "
                f"{other[2][0]} (set the same env.eval.horizon)"
            )
            continue
        # the expert reference (env=gym) is written by every job of a map: one copy is kept,
        # and copies that differ are a protocol mismatch, not a duplicate job
        same_expert = {
            k for k, r in zip(keys, recs) if k[0] == EXPERT and k in expert_of and expert_of[k] == r
        }
        differ = [
            k
            for k, r in zip(keys, recs)
            if k[0] == EXPERT and k in expert_of and k not in same_expert
        ]
        if differ:
            problems.append(
                f"mixed: the expert of {differ[0][1]} in {job} differs from that in "
                f"{owner[differ[0]]} (another environment version or evaluation)"
            )
            continue
        recs = [r for k, r in zip(keys, recs) if k not in same_expert]
        keys = [k for k in keys if k not in same_expert]
        clash = sorted({str(owner[k]) for k in keys if k in owner})
        if clash:
            problems.append(
                f"duplicated: {job} repeats cells of {clash} (same method, map and "
                "noise level; pass one run per method)"
            )
            continue
        owner.update(dict.fromkeys(keys, job))
        expert_of.update({k: r for k, r in zip(keys, recs) if k[0] == EXPERT})
        for r in recs:
            if r.get("horizon") is not None:
                horizon_of.setdefault(r["map"], (r["horizon"], job))
        planner = (protocol or {}).get("planner")
        records += [{**r, "planner": planner} if planner is not None else r for r in recs]
        logger.info("compare: read %s", result)
    if problems:
        text = "compare: the sweep is not whole:\n  " + "\n  ".join(problems)
        if not allow_incomplete:
            raise ValueError(
                text + "\n(re-run the missing jobs, e.g. with resume=true, or pass "
                "--allow-incomplete to compare the complete ones only)"
            )
        logger.warning("%s\nusing the %d complete jobs only", text, len({*owner.values()}))
    if not records:
        raise ValueError("compare: no complete job to compare")
    return records


def write_csv(path: str | Path, records: Sequence[dict[str, Any]]) -> Path:
    """Writes records with :data:`CSV_FIELDS` columns (missing values left empty)."""
    return runs.write_csv(path, records, CSV_FIELDS)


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
    methods = list(dict.fromkeys(r["method"] for r in records))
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
