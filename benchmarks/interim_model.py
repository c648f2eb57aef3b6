"""A model folder from a training run in progress, so that ``study sensitivity`` and ``bench model`` can judge it.

DeepTIO's weights come from ``RUN/<stage>.safetensors`` when the stage is finished, else from
``RUN/state_<stage>.safetensors`` (its last completed epoch); the VINet teacher from ``RUN/teacher.safetensors``
(or ``state_teacher``); ``normalisation.json`` and the pair sub-sampling from the run. No covariance
recalibration yet: ``cov_scale`` = 1.

    python benchmarks/interim_model.py runs/g/train/run --stage odometry --out runs/g/interim
    hybrid-tio study sensitivity --model runs/g/interim --data SEQ ... --out runs/g/sens_interim
"""

from __future__ import annotations

import argparse
from pathlib import Path

from torch import nn

from hybrid_tio.core.config_tree import load_yaml
from hybrid_tio.learned import checkpoint, normalisation
from hybrid_tio.learned.bundle import BundleConfig, save_bundle
from hybrid_tio.learned.model import build
from hybrid_tio.learned.train import TrainConfig


def _weights(run: Path, stage: str, model: nn.Module, cfg: TrainConfig, key: str) -> str:
    """Load the stage's final weights, or its last epoch's; returns what was read."""
    final = run / f"{stage}.safetensors"
    if final.is_file():
        checkpoint.load_weights(final, model, cfg.model)
        return final.name
    meta = checkpoint.load_train_state_models(run / f"state_{stage}.safetensors", {key: model})
    return f"state_{stage}.safetensors (epoch {meta['epoch']})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", type=Path, help="training run folder (hybrid-tio train --out)")
    ap.add_argument("--stage", default="odometry", choices=["odometry", "finetune"], help="DeepTIO stage to take")
    ap.add_argument("--out", type=Path, required=True, help="model folder to write")
    a = ap.parse_args()
    cfg = load_yaml(a.run / "config.yaml", TrainConfig)
    model = build(cfg.model)
    used = [_weights(a.run, a.stage, model, cfg, "model")]
    teacher = None
    if (a.run / "teacher.safetensors").is_file() or (a.run / "state_teacher.safetensors").is_file():
        teacher = build(cfg.model, teacher=True)
        used.append(_weights(a.run, "teacher", teacher, cfg, "teacher"))
    norm = normalisation.load(a.run / "normalisation.json")
    save_bundle(a.out, BundleConfig(model=cfg.model, data=cfg.data, cov_scale=1.0), model, norm, teacher)
    print(f"{a.out}: {', '.join(used)}")


if __name__ == "__main__":
    main()
