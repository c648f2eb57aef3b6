"""Screen training recipes for image dependence on a small suite (train/validation only), equal step budgets.

Each recipe is one ``hybrid-tio train --stage all`` run (compact preset, bf16 autocast, 8 odometry epochs of at
most 112 cuts, 1 finetune epoch) into ``OUT/<name>``; the table gives the validation per-pair RMSE next to the
mean predictor's (the labels' spread at that pair rate: below it, the run learned something) and the image
dependence that ``train`` prints (per-pair RMSE with the validation thermal frames shuffled in time / real; 1 =
the images are ignored). Recipes marked ``flow`` start their encoders from ``--flow`` (a ``flow.safetensors``).

    python benchmarks/recipe_screen.py --data runs/g/mini --out runs/g/rec --flow runs/g/train/run/flow.safetensors

The small suite of the 2026-12-16 screening (hand-held, seeds outside every suite; ``manifest.yaml`` with
``train: [tr_corridor, tr_office, tr_library, tr_apartment]``, ``val: [va_corridor, va_office]``, ``test: []``):

    hybrid-tio simulate --scenario corridor --duration 45 --seed 9201 --out runs/g/mini/tr_corridor
    hybrid-tio simulate --scenario office --duration 45 --seed 9202 --out runs/g/mini/tr_office
    hybrid-tio simulate --scenario library --duration 45 --seed 9203 --out runs/g/mini/tr_library
    hybrid-tio simulate --scenario apartment --duration 45 --seed 9204 --out runs/g/mini/tr_apartment
    hybrid-tio simulate --scenario corridor --duration 40 --seed 9205 --out runs/g/mini/va_corridor
    hybrid-tio simulate --scenario office --duration 40 --seed 9206 --out runs/g/mini/va_office
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from hybrid_tio.core.manifest import read_manifest
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.learned.dataset import DataConfig, PairDataset

BUDGET = [
    "--set",
    "bf16_autocast=true",
    "--set",
    "odometry.epochs=8",
    "--set",
    "odometry.lr_step_epochs=4",
    "--set",
    "finetune.epochs=1",
    "--set",
    "max_cuts_per_epoch=112",
    "--set",
    "max_val_cuts=60",
]
AUG = [
    "--set",
    "data.thermal_norm=per_frame",
    "--set",
    "imu_augment.dropout=0.5",
    "--set",
    "imu_augment.offset_fraction=0.3",
]
STRIDE1 = ["--set", "data.target_fps=15"]
PER_FRAME = ["--set", "data.thermal_norm=per_frame"]
HIGHPASS = ["--set", "data.thermal_norm=highpass"]
RECIPES: dict[str, tuple[str, list[str], bool]] = {
    "A": ("imu_thermal_sf", [], False),
    "B": ("imu_thermal_sf", AUG, False),
    "C": ("imu_thermal_sf", AUG + STRIDE1, False),
    "T_global": ("thermal", STRIDE1, False),
    "T_perframe": ("thermal", STRIDE1 + PER_FRAME, False),
    "T_highpass": ("thermal", STRIDE1 + HIGHPASS, False),
    "S_noskip": ("imu_thermal_sf", STRIDE1 + HIGHPASS + AUG[2:] + ["--set", "model.imu_skip=false"], False),
    "S_skip": ("imu_thermal_sf", STRIDE1 + HIGHPASS + AUG[2:], False),
    "TF_highpass": ("thermal", STRIDE1 + HIGHPASS, True),
    "TF_thermal": ("thermal", STRIDE1 + PER_FRAME, True),
    "TF_thermal_long": (
        "thermal",
        STRIDE1 + PER_FRAME + ["--set", "odometry.epochs=24", "--set", "odometry.lr_step_epochs=8"],
        True,
    ),
    "TF_imu": ("imu_thermal_sf", STRIDE1 + PER_FRAME + ["--set", "imu_augment.dropout=0.3"], True),
}
"""name -> (variant, extra ``--set`` options, encoders from the flow pre-training)."""


def mean_predictor_rmse(suite: Path, target_fps: float, width: int = 128, height: int = 96) -> tuple[float, float]:
    """Per-pair RMSE (m, deg) of predicting the mean validation label at ``target_fps`` pairs per second."""
    seqs = [Sequence.open(p) for p in read_manifest(suite)["val"]]
    ds = PairDataset(seqs, width, height, 20, DataConfig(target_fps=target_fps))
    ys = np.concatenate([ds.cut_labels(c) for c in ds.all_cuts()])
    e = ys - ys.mean(0)
    return float(np.sqrt((e[:, :3] ** 2).sum(1).mean())), float(np.degrees(np.sqrt((e[:, 3:] ** 2).sum(1).mean())))


def train(name: str, suite: Path, out: Path, flow: Path | None) -> dict:
    variant, extra, from_flow = RECIPES[name]
    run = out / name
    if not (run / "model" / "config.yaml").is_file():
        run.mkdir(parents=True, exist_ok=True)
        if from_flow:
            if flow is None:
                raise SystemExit(f"recipe {name} needs --flow")
            shutil.copy(flow, run / "flow.safetensors")
        cmd = [
            sys.executable,
            "-m",
            "hybrid_tio.app.cli",
            "train",
            "--stage",
            "all",
            "--preset",
            "compact",
            "--variant",
            variant,
            "--data",
            str(suite),
            *BUDGET,
            *extra,
            "--out",
            str(run),
        ]
        with open(out / f"{name}.log", "w") as log:
            subprocess.run(
                cmd, check=True, stdout=log, stderr=subprocess.STDOUT, env={**os.environ, "OMP_NUM_THREADS": "1"}
            )
    text = (out / f"{name}.log").read_text()
    return json.loads(text[text.index("{") : text.rindex("}") + 1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True, help="suite folder with manifest.yaml (train and val lists)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--flow", type=Path, default=None, help="flow.safetensors for the flow-initialised recipes")
    ap.add_argument("--recipes", nargs="+", default=list(RECIPES))
    a = ap.parse_args()
    print(
        "| recipe | variant | options | val t RMSE (m) | mean pred. (m) | val r RMSE (deg) | mean pred. (deg) "
        "| shuffled/real t | shuffled/real r |"
    )
    print("|---|---|---|---:|---:|---:|---:|---:|---:|")
    for name in a.recipes:
        variant, extra, from_flow = RECIPES[name]
        res = train(name, a.data, a.out, a.flow)
        fps = 15.0 if "data.target_fps=15" in extra else 4.5
        mt, mr = mean_predictor_rmse(a.data, fps)
        opts = " ".join(x for x in extra if x != "--set") + (" flow-init" if from_flow else "")
        print(
            f"| {name} | {variant} | {opts or 'defaults'} | {res['val_t_rmse_m']:.4f} | {mt:.4f} "
            f"| {res['val_r_rmse_deg']:.2f} | {mr:.2f} "
            f"| {res['val_shuffled_thermal_t_ratio']:.3f} | {res['val_shuffled_thermal_r_ratio']:.3f} |"
        )


if __name__ == "__main__":
    main()
