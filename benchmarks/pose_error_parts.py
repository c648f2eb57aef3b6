"""Where a DeepTIO model's relative-pose error comes from: per-pair errors of its output and of its parts.

For each sequence (the IMU on the camera clock, as ``run --mode end2end`` does) the model runs over the whole
sequence with its LSTM state carried, and each pair's label-space output ``[t (m), euler (rad)]`` is split into
* ``full``: the output;
* ``imu_prior``: the frozen IMU skip ``W vec(imu) + b`` alone, ungated (``learned/imu_prior.py``);
* ``gated_prior``: the skip as the model adds it, times its learned gate;
* ``deep``: the rest, ``full - gated_prior`` (the regressor's own output);
* ``full_t+prior_r``: the output's translation with the ungated prior's rotation.

Printed per part: per-pair RMSE of translation (cm) and rotation (deg), the RMSE of the error summed over 15
pairs (1 s at 15 pairs/s: yaw in deg, translation in cm), and the end2end ATE (m, SE(3)-aligned, and as % of the
path) of the chained camera poses. Then, for the full output, the per-axis RMSE of the translation error summed
over 15, 75 and 150 pairs (camera axes x right, y down, z forward, cm): an error that grows faster than the square
root of the count is correlated (a drift, not noise). Models without an IMU skip are refused.

    python benchmarks/pose_error_parts.py data/suite/hh_corridor_4 data/suite/hh_library_5 [--model models/compact]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import Trajectory
from hybrid_tio.eval.metrics import align, ate, rmse
from hybrid_tio.factors.clock import on_camera_clock
from hybrid_tio.learned.bundle import load_bundle
from hybrid_tio.learned.dataset import Cut, PairDataset, frame_stride
from hybrid_tio.learned.inference import DEFAULT_MODEL
from hybrid_tio.learned.inference_config import InferenceConfig
from hybrid_tio.learned.labels import T_from_label

CHUNK_PAIRS = 64
"""Pairs per forward call (the LSTM state is carried between calls)."""


def model_parts(seq: Sequence, folder: Path) -> dict[str, np.ndarray]:
    """Labels and each part's (P, 6) label-space outputs over the whole sequence (fp32 model)."""
    cfg, model, norm = load_bundle(folder)
    if model.imu_skip is None:
        raise SystemExit(f"{folder}: the model has no IMU skip to separate")
    model.eval()
    seq = on_camera_clock(seq, InferenceConfig().clock).seq
    ds = PairDataset([seq], cfg.model.width, cfg.model.height, cfg.model.imu_samples, cfg.data)
    chain = ds.data[0].chain(frame_stride(seq.sensors.thermal.rate_hz, cfg.data.target_fps))
    seen: dict[str, list[np.ndarray]] = {"prior": [], "gate": []}
    hooks = [model.imu_skip.register_forward_hook(lambda m, i, o: seen["prior"].append(o.reshape(-1, 6).numpy())),
             model.skip_gate.register_forward_hook(
                 lambda m, i, o: seen["gate"].append(torch.sigmoid(o).reshape(-1, o.shape[-1]).numpy()))]
    labels, full, state = [], [], None
    with torch.no_grad():
        for j in range(0, len(chain) - 1, CHUNK_PAIRS):
            b = ds.batch([Cut(0, chain[j:j + CHUNK_PAIRS + 1])], norm, labels=True)
            out = model(torch.from_numpy(b.thermal), torch.from_numpy(b.imu), state)
            state = out["state"]
            full.append(torch.cat([out["t"], out["r"]], -1)[0].numpy())
            labels.append(b.y[0])
    for h in hooks:
        h.remove()
    y, full_out = np.concatenate(labels).astype(np.float64), np.concatenate(full).astype(np.float64)
    prior, gate = np.concatenate(seen["prior"]), np.concatenate(seen["gate"])
    if gate.shape[1] == 3:  # imu_skip_gate_rotation false: the prior's rotation is added whole
        gate = np.concatenate([gate, np.ones_like(gate)], 1)
    mixed = full_out.copy()
    mixed[:, 3:] = prior[:, 3:]
    return {"labels": y, "full": full_out, "imu_prior": prior, "gated_prior": gate * prior,
            "deep": full_out - gate * prior, "full_t+prior_r": mixed, "gate": gate}


def chained(labels: np.ndarray) -> np.ndarray:
    """(P+1, 4, 4) camera poses of chained label-space relative poses, from the identity."""
    poses = [np.eye(4)]
    for y in labels:
        poses.append(poses[-1] @ T_from_label(y))
    return np.stack(poses)


def summed_rmse(e: np.ndarray, n: int) -> np.ndarray:
    """Per-column RMSE of the errors ``e`` (P, d) summed over consecutive blocks of ``n`` pairs."""
    k = len(e) // n
    return np.sqrt((e[:k * n].reshape(k, n, -1).sum(1) ** 2).mean(0))


def report(name: str, parts: dict[str, np.ndarray]) -> None:
    y = parts["labels"]
    truth = chained(y)
    path = Trajectory(np.arange(len(truth), dtype=np.float64), truth).path_length()
    print(f"{name}: {len(y)} pairs, path {path:.1f} m, median gate [t, r] "
          f"{[round(float(g), 2) for g in np.median(parts['gate'], 0)]}")
    for part in ("full", "imu_prior", "gated_prior", "deep", "full_t+prior_r"):
        e = parts[part] - y
        est = chained(parts[part])
        err = rmse(ate(truth, align(truth, est, "se3").apply(est)))
        print(f"  {part:15s} t {100 * np.sqrt((e[:, :3] ** 2).sum(1).mean()):6.2f} cm  "
              f"r {np.degrees(np.sqrt((e[:, 3:] ** 2).sum(1).mean())):6.3f} deg  "
              f"1 s sums: yaw {np.degrees(summed_rmse(e[:, 5:6], 15)[0]):5.2f} deg, "
              f"t {100 * np.linalg.norm(summed_rmse(e[:, :3], 15)):5.1f} cm  "
              f"ATE {err:6.3f} m ({100 * err / path:.1f} %)")
    e = parts["full"][:, :3] - y[:, :3]
    for n in (15, 75, 150):
        print(f"  full translation error summed over {n:3d} pairs, RMSE x/y/z (cm): "
              f"{[round(float(v), 1) for v in 100 * summed_rmse(e, n)]}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("sequences", nargs="+", type=Path)
    ap.add_argument("--model", type=Path, default=DEFAULT_MODEL)
    args = ap.parse_args()
    for root in args.sequences:
        report(root.name, model_parts(Sequence.open(root), args.model))


if __name__ == "__main__":
    main()
