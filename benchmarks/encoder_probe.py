"""Linear probe of thermal encoders: how much pair motion their pooled features carry.

For each encoder, the fusion features of every thermal pair (``VisualBranch``: FlowNetS, grid pooling,
standardised) are regressed onto the pair's label ``[t (m), euler (rad)]`` by ridge (``imu_prior.fit_linear`` on
standardised labels), fitted on training pairs and scored on validation pairs. Printed per encoder and ridge: the
validation per-pair RMSE of translation (m) and rotation (deg), beside the mean predictor's. Features at the mean
predictor's level carry no motion a linear map can read.

Encoders: a randomly initialised one, each ``--flow`` file (a run's ``flow.safetensors``), and the thermal and
hallucination branches of ``--model``. Train and validation splits only.

    python benchmarks/encoder_probe.py --data data/suite_v2 --model models/compact \\
        --flow runs/s25/ungated/run/flow.safetensors
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file

from hybrid_tio.core.manifest import read_manifest
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.learned.bundle import load_bundle
from hybrid_tio.learned.dataset import DataConfig, PairDataset
from hybrid_tio.learned.imu_prior import fit_linear
from hybrid_tio.learned.model import VisualBranch
from hybrid_tio.learned.normalisation import Normalisation
from hybrid_tio.learned.presets import ModelConfig
from hybrid_tio.learned.validation import label_rmse, spread


def probe(f_train: np.ndarray, y_train: np.ndarray, f_val: np.ndarray, y_val: np.ndarray,
          ridge: float) -> tuple[float, float]:
    """Validation (t, r) RMSE of the ridge map features -> labels fitted on the training pairs."""
    scale = y_train.std(0) + 1e-12
    W, b = fit_linear(f_train, y_train / scale, ridge)
    return label_rmse((f_val @ W.T + b) * scale - y_val)


def thermal_pairs(roots: list[Path], m: ModelConfig, data: DataConfig, norm: Normalisation,
                  cuts: int) -> tuple[torch.Tensor, np.ndarray]:
    """Normalised thermal pairs (P, 2, H, W) and labels (P, 6) of at most ``cuts`` evenly spread cuts (the IMU is
    read as recorded: only the thermal frames and their labels are used)."""
    seqs = [Sequence.open(p) for p in roots]
    ds = PairDataset(seqs, m.width, m.height, m.imu_samples, data)
    chosen = spread(ds.all_cuts(), cuts)
    th, y = [], []
    for i in range(0, len(chosen), 16):
        b = ds.batch(chosen[i:i + 16], norm)
        th.append(b.thermal.reshape(-1, *b.thermal.shape[2:]))
        y.append(b.y.reshape(-1, 6))
    return torch.from_numpy(np.concatenate(th)), np.concatenate(y).astype(np.float64)


def features(branch: VisualBranch, pairs: torch.Tensor) -> np.ndarray:
    """(P, d) fusion features of thermal pairs (each frame on the three channels of its half, as the model does)."""
    branch.eval()
    with torch.no_grad():
        return np.concatenate([branch(pairs[i:i + 64].repeat_interleave(3, dim=1))[0].numpy()
                               for i in range(0, len(pairs), 64)]).astype(np.float64)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True, help="suite folder with manifest.yaml")
    ap.add_argument("--model", type=Path, default=Path("models/compact"), help="bundle: its branches, input size, "
                    "pair rate and normalisation")
    ap.add_argument("--flow", type=Path, action="append", default=[], help="a flow.safetensors to probe (repeat)")
    ap.add_argument("--train-cuts", type=int, default=300)
    ap.add_argument("--val-cuts", type=int, default=100)
    ap.add_argument("--ridge", type=float, nargs="+", default=[0.01, 0.1, 1.0])
    a = ap.parse_args()
    cfg, model, norm = load_bundle(a.model)
    splits = read_manifest(a.data)
    xt, yt = thermal_pairs(splits["train"], cfg.model, cfg.data, norm, a.train_cuts)
    xv, yv = thermal_pairs(splits["val"], cfg.model, cfg.data, norm, a.val_cuts)
    t, r = label_rmse(yv - yt.mean(0))
    print(f"{len(xt)} training and {len(xv)} validation pairs; mean predictor: t {t:.4f} m, r {r:.3f} deg")
    torch.manual_seed(0)
    shipped = model.thermal or model.halluc
    rows = shipped.pool.ph.shape[1]  # the bundle's pooling grid rows
    encoders: dict[str, VisualBranch] = {"random init (seed 0)": VisualBranch(cfg.model, rows)}
    for path in a.flow:
        branch = VisualBranch(cfg.model, rows)
        branch.encoder.load_state_dict(load_file(str(path)))
        encoders[f"flow-pretrained {path}"] = branch
    for name in ("thermal", "halluc"):
        if getattr(model, name) is not None:
            encoders[f"{a.model} {name} branch"] = getattr(model, name)
    for name, branch in encoders.items():
        ft, fv = features(branch, xt), features(branch, xv)
        for ridge in a.ridge:
            t, r = probe(ft, yt, fv, yv, ridge)
            print(f"{name}, ridge {ridge:g}: t {t:.4f} m, r {r:.3f} deg", flush=True)


if __name__ == "__main__":
    main()
