"""Pieces shared by the studies: where results go, the machine record, the command line that
produced a result, and the toy_text test-time noise of the structure studies (a spurious "bad"
feature on the safe states, the analogue of the gridworld noise of section 4.1 of Boularias,
Kroemer & Peters 2012: "randomly selected states have been noised").
"""

from __future__ import annotations

import json
import os
import platform
import shlex
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from salnet.experiments.runs import write_text
from salnet.model.mdp import StructuredMDP

__all__ = [
    "STRUCTURE_ROWS",
    "bad_kind",
    "check_nonnegative_int",
    "command_line",
    "default_results_dir",
    "machine_info",
    "machine_line",
    "noised_features",
    "safe_states",
    "with_features",
    "write_results",
]

#: (label, model, planner) rows of the structure studies: SAL with each planner and
#: neighbourhood, MaxEnt and MCE IRL planned greedily.
STRUCTURE_ROWS: tuple[tuple[str, str, str], ...] = (
    ("SAL a2", "sal", "alpha_expansion"),
    ("SAL a2_rescaled", "sal", "alpha_expansion_rescaled"),
    ("SAL map", "sal", "map"),
    ("SAL greedy", "sal", "greedy"),
    ("SAL+planned a2", "sal_planned", "alpha_expansion"),
    ("SAL+planned map", "sal_planned", "map"),
    ("SAL+planned greedy", "sal_planned", "greedy"),
    ("SAL+noised a2", "sal_noised", "alpha_expansion"),
    ("SAL+noised map", "sal_noised", "map"),
    ("SAL+planned+noised map", "sal_planned_noised", "map"),
    ("MaxEnt", "maxent", "greedy"),
    ("MCE IRL", "mce_irl", "greedy"),
)


def default_results_dir() -> Path:
    """``bench/results/`` of the source checkout this package runs from (where the README's
    result links point); ``./results`` when salnet is installed without its repository."""
    root = Path(__file__).resolve().parents[3]
    if (root / "pyproject.toml").is_file() and (root / "bench").is_dir():
        return root / "bench" / "results"
    return Path.cwd() / "results"


def command_line(study: str, argv: Sequence[str] | None) -> str:
    """The command that reproduces a result: ``python -m salnet.experiments.studies.<study>
    ...``."""
    words = ["python", "-m", f"salnet.experiments.studies.{study}", *(argv or [])]
    return " ".join(shlex.quote(w) if w else "''" for w in words)


def check_nonnegative_int(name: str, value: Any, *, minimum: int = 0) -> int:
    """``value`` if it is an integer >= ``minimum`` (bools refused)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


def machine_info() -> dict[str, Any]:
    """Platform, CPU, thread settings and library versions of this process."""
    import maxflow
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


def machine_line(info: dict[str, Any]) -> str:
    """One line of :func:`machine_info` for a Markdown header."""
    return (
        f"{info['processor']}, {info['cpu_count']} CPU(s), torch threads "
        f"{info['torch_threads']}, BLAS {info['blas_threads']}; {info['platform']}; "
        f"numpy {info['numpy']}, torch {info['torch']}, PyMaxflow {info['pymaxflow']}; "
        f"{info['date']}"
    )


def write_results(
    out: str | Path, name: str, data: Any, markdown: str, *, indent: int = 2
) -> tuple[Path, Path]:
    """Writes ``<out>/<name>.json`` and ``<name>.md`` atomically
    (:func:`salnet.experiments.runs.write_text`: an interrupted study leaves the previous
    results, not half a file); returns both paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    js, md = out / f"{name}.json", out / f"{name}.md"
    write_text(js, json.dumps(data, indent=indent) + "\n")
    write_text(md, markdown)
    return js, md


# ---------------------------------------------------------------------------- toy_text noise
def bad_kind(task: Any) -> int:
    """The outcome feature of a :func:`~salnet.envs.gym.from_gymnasium` task with the lowest
    true weight (terminal kinds first on ties): the spurious "bad" feature of the test noise."""
    w = np.asarray(task.true_weights)
    terminal = np.array(["terminal" in n for n in task.feature_names])
    return int(np.lexsort((~terminal, w))[0])


def safe_states(task: Any, expert: np.ndarray) -> tuple[np.ndarray, str]:
    """Environment states eligible for the spurious bad feature, and the rule that chose them.

    ``"all_actions"``: states none of whose actions can lead to the bad outcome kind (FrozenLake,
    CliffWalking). Where that set is empty -- in Taxi every state has an illegal pickup/dropoff,
    the bad kind -- ``"expert_action"``: states whose optimal (expert) action's outcome is not
    bad, so the noise lands on states the expert crosses safely, as on the gridworld's free cells.

    Args:
        task: a :func:`~salnet.envs.gym.from_gymnasium` task.
        expert: ``(S,)`` the expert's action per MDP state.

    Returns:
        The sorted safe environment states and the rule's name.
    """
    mdp, k = task.mdp, bad_kind(task)
    feats = mdp.features.cpu().numpy()
    ps = mdp.pair_state.cpu().numpy()
    pa = mdp.pair_action.cpu().numpy()
    S = task.num_env_states
    risky = np.zeros(mdp.num_states, bool)
    np.logical_or.at(risky, ps, feats[:, k] > 0)
    safe = np.flatnonzero(~risky[:S])
    if len(safe):
        return safe, "all_actions"
    on_expert = pa == np.asarray(expert)[ps]
    bad_expert = np.zeros(mdp.num_states, bool)
    np.logical_or.at(bad_expert, ps[on_expert], feats[on_expert, k] > 0)
    return np.flatnonzero(~bad_expert[:S]), "expert_action"


def noised_features(task: Any, p: float, rng: np.random.Generator, safe: np.ndarray) -> np.ndarray:
    """``(P, K)`` features with U[0, 0.2] added to the bad kind on a fraction ``p`` of ``safe``
    (the same draw on every action of a state)."""
    mdp, k = task.mdp, bad_kind(task)
    feats: np.ndarray = mdp.features.cpu().numpy().copy()
    ps = mdp.pair_state.cpu().numpy()
    n = round(p * len(safe))
    cells = rng.choice(safe, size=n, replace=False)
    noise = np.zeros(mdp.num_states)
    noise[cells] = rng.uniform(0.0, 0.2, size=n)
    feats[:, k] += noise[ps]
    return feats


def with_features(mdp: StructuredMDP, feats: np.ndarray) -> StructuredMDP:
    """A copy of ``mdp`` (same dynamics, graph, ``mu0`` and horizon) with ``(P, K)`` features."""
    import scipy.sparse as sp

    trans = sp.csr_matrix(
        (mdp.trans_prob.numpy(), (mdp.trans_pair.numpy(), mdp.trans_next.numpy())),
        shape=(mdp.num_pairs, mdp.num_states),
    )
    return StructuredMDP.from_pairs(
        mdp.pair_state,
        mdp.pair_action,
        trans,
        feats,
        mdp.edges,
        mdp.initial,
        mdp.discount,
        mdp.edge_features,
        num_states=mdp.num_states,
        num_actions=mdp.num_actions,
        horizon=mdp.horizon,
        initial_scale=float(mdp.initial.sum()),
    )
