"""Evaluate learned models with the env's protocol: Fig. 2(e, f) for the gridworld (sec. 4.1),
Fig. 4 / Table 2 for ``env=grasp`` (sec. 4.2; Boularias, Kroemer & Peters 2012).

Thin Hydra wrapper: ``conf/evaluate.yaml`` is validated against
:class:`salnet.experiments.schema.EvaluateConfig` and the env plug-in's schema; models come from
``checkpoint=PATH`` / ``checkpoints=[A,B]`` (``train.py`` checkpoints), from
``weights.reward=[...] weights.edge=[...]`` (or ``weights=sal_paper``), or, for envs that can
(``env=grasp``), are retrained. :func:`salnet.experiments.runner.run_evaluate` writes the env's
result files (``results.json``, ...), ``evaluation.json`` and, last, ``manifest.json``.

Examples:
    python evaluate.py checkpoint=outputs/train/<run>/checkpoint.pt env.eval.noise_levels=[0,0.5,1]
    python evaluate.py weights.reward=[1.2,-18.0] weights.edge=[0.28] weights.method=sal
    python evaluate.py -m experiment=fig2_paper_weights
    python evaluate.py env=grasp

Given ``checkpoint=PATH`` and no ``env`` / ``experiment`` setting, the checkpoint's own env and
task settings are added to the command line
(:func:`salnet.experiments.runner.checkpoint_env_overrides`), e.g. ``env=gym
++env.make_kwargs.map_name=8x8`` for a FrozenLake 8x8 run; the added overrides are printed.
"""

from __future__ import annotations

import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from salnet.experiments.hydra_glue import hydra_metadata
from salnet.experiments.runner import checkpoint_env_overrides, run_evaluate, user_errors
from salnet.experiments.schema import register_configs

register_configs()
evaluate = run_evaluate  # the plain function behind the script (typed config, output folder)


@hydra.main(version_base="1.3", config_path="conf", config_name="evaluate")
def main(cfg: DictConfig) -> None:
    out = HydraConfig.get().runtime.output_dir
    with user_errors("evaluate.py"):  # bad settings: their message, no traceback
        run_evaluate(OmegaConf.to_object(cfg), out, metadata=hydra_metadata(cfg))  # type: ignore[arg-type]
    print(f"evaluate.py: outputs in {out}")


if __name__ == "__main__":
    inferred = checkpoint_env_overrides(sys.argv[1:])
    if inferred:  # the checkpoint's env and task: Hydra composes them like typed overrides
        print(f"evaluate.py: from the checkpoint: {' '.join(inferred)}")
        sys.argv += inferred
    main()
