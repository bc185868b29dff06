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
Without ``env=``, a checkpoint's env and task come from it (runner.add_checkpoint_env).
"""

from __future__ import annotations

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from salnet.experiments.hydra_glue import hydra_metadata
from salnet.experiments.runner import add_checkpoint_env, run_evaluate, user_errors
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
    add_checkpoint_env("evaluate.py")  # checkpoint=PATH without env=: the checkpoint's env
    main()
