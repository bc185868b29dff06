"""Train a reward (and edge) model on any registered env (default: the gridworld of sec. 4.1;
``env=grasp``: the grasping experiment of sec. 4.2; Boularias, Kroemer & Peters 2012).

Thin Hydra wrapper: ``conf/train.yaml`` is validated against
:class:`salnet.experiments.schema.TrainConfig` and the env plug-in's schema, then
:func:`salnet.experiments.runner.run_train` validates every setting, trains through the plug-in
and writes ``checkpoint.pt``, ``metrics.json``, ``tensorboard/`` and, last, ``manifest.json``
into a fresh run directory (with ``evaluate_after=true`` also the env's evaluation files).

Examples:
    python train.py method=maxent trainer.max_iter=50
    python train.py env=grasp method=amn
    python train.py -m experiment=fig2 hydra/launcher=joblib
"""

from __future__ import annotations

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from salnet.experiments.hydra_glue import hydra_metadata
from salnet.experiments.runner import run_train, user_errors
from salnet.experiments.schema import register_configs

register_configs()
train = run_train  # the plain function behind the script (typed config, output folder)


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> float | None:
    out = HydraConfig.get().runtime.output_dir
    with user_errors("train.py"):  # bad settings: their message, no traceback
        metrics = run_train(OmegaConf.to_object(cfg), out, metadata=hydra_metadata(cfg))  # type: ignore[arg-type]
    print(f"train.py: outputs in {out}")
    return metrics.get("objective")


if __name__ == "__main__":
    main()
