"""Studies: the measurements behind the README's numbers, as library functions.

Each study module ``salnet.experiments.studies.<name>`` has a typed options dataclass (checked
in ``__post_init__``), ``run(options) -> records`` (plain JSON-serialisable dicts and lists), a
``write(records, options)`` that writes the JSON and Markdown results (and figures) into
``options.out`` (default ``bench/results/`` of the source checkout), and a command line:

    .venv/bin/python -m salnet.experiments.studies.structure_benefit --quick

Studies: :mod:`~.structure_benefit` (does the learned structure help? issue 9),
:mod:`~.grasp_structure` (its grasp part), :mod:`~.fig2_reproduction` (Fig. 2(e, f) of
Boularias, Kroemer & Peters 2012 under several weight normalisations), :mod:`~.robust_planning`
(``planner=robust``, issue 20), :mod:`~.user_defaults` (the defaults on toy_text, issue 15),
:mod:`~.objectworld` (linear / RBF / MLP rewards), :mod:`~.gridworld_modules` (MLP rewards on the
gridworld, issue 16), :mod:`~.gym_bridge` (exact returns vs ``env.step`` rollouts) and
:mod:`~.mesh_face_labels` (grasp ground truth from face labels). Shared pieces live in
:mod:`~.common`. Timing benchmarks stay in ``bench/``.

Importing this package imports no study (and so no optional dependency such as gymnasium).
"""

STUDIES = (
    "fig2_reproduction",
    "grasp_structure",
    "gridworld_modules",
    "gym_bridge",
    "mesh_face_labels",
    "objectworld",
    "robust_planning",
    "structure_benefit",
    "user_defaults",
)

__all__ = ["STUDIES"]
