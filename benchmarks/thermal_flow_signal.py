"""How much camera motion a classical matcher finds in normalised thermal pairs, per thermal normalisation mode.

For each pair (frames ``--stride`` apart) the whole-image shift found by phase correlation
(``cv2.phaseCorrelate`` with a Hann window) on the normalised frames is compared with the shift that the
ground-truth camera rotation predicts for the image centre (``K R^T e_z``, translation parallax ignored). A mode
whose frames show the scene gives shifts that follow the rotation; a mode whose frames are dominated by the
camera's static pattern (vignetting, column stripes, dead pixels) gives shifts near zero whatever the motion.

    python benchmarks/thermal_flow_signal.py data/suite/hh_corridor_4 data/suite/hh_library_5 --stride 3

Printed per mode: pairs, correlation of found and predicted horizontal shift, median |error| (px), share of
pairs within 2 px, median |predicted| (px). Train/validation sequences only when choosing a mode.
"""

from __future__ import annotations

import argparse
import itertools
from pathlib import Path

import cv2
import numpy as np

from hybrid_tio.core.conventions import ns_to_s
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.learned.labels import camera_relative_poses
from hybrid_tio.learned.normalisation import THERMAL_MODES, Normalisation


def predicted_shift(K: np.ndarray, R_rel: np.ndarray) -> np.ndarray:
    """Pixel shift (dx, dy) of the image centre of frame k-1 in frame k under the camera rotation ``R_rel``
    (``R_{c,k-1}^T R_{c,k}``)."""
    p = K @ (R_rel.T @ np.array([0.0, 0.0, 1.0]))
    return p[:2] / p[2] - K[:2, 2]


def found_shift(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Phase-correlation shift (dx, dy) of ``b`` against ``a`` (float32 images)."""
    win = cv2.createHanningWindow((a.shape[1], a.shape[0]), cv2.CV_32F)
    (dx, dy), _ = cv2.phaseCorrelate(a.astype(np.float32), b.astype(np.float32), win)
    return np.array([dx, dy])


def chain(seq: Sequence, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Raw counts (N + 1, H, W) of the frames 0, stride, 2 stride, ... that ground truth covers, each read once,
    and the predicted shifts (N, 2) px of their N consecutive pairs."""
    gt = seq.groundtruth_or_raise()
    t = ns_to_s(seq.thermal.stamps_ns)
    idx = np.flatnonzero((t >= gt.stamps_s[0]) & (t <= gt.stamps_s[-1]))[::stride]
    cam = seq.sensors.thermal
    T = camera_relative_poses(gt, t[idx[:-1]], t[idx[1:]], cam.T_body_sensor)
    pred = np.stack([predicted_shift(cam.K, Ti[:3, :3]) for Ti in T])
    return np.stack([seq.thermal.load(int(i)) for i in idx]), pred


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sequences", nargs="+", type=Path)
    ap.add_argument("--stride", type=int, default=3, help="frames between the two frames of a pair")
    a = ap.parse_args()
    seqs = [Sequence.open(p) for p in a.sequences]
    chains = [chain(s, a.stride) for s in seqs]
    pred = np.concatenate([p for _, p in chains])
    # global statistics of these sequences' first frames (only the global mode uses them)
    first = np.stack([c[0].astype(np.float64) for c, _ in chains])
    print("| mode | pairs | corr(dx) | median abs error (px) | within 2 px | median abs predicted (px) |")
    print("|---|---:|---:|---:|---:|---:|")
    for mode in THERMAL_MODES:
        norm = Normalisation(float(first.mean()), float(max(first.std(), 1.0)), [0.0] * 3, [1.0] * 3,
                             [0.0] * 7, [1.0] * 7, mode)
        found = []
        for counts, _ in chains:
            frames = norm.thermal(counts)
            found += [found_shift(x, y) for x, y in itertools.pairwise(frames)]
        f = np.stack(found)
        err = np.abs(f[:, 0] - pred[:, 0])
        print(f"| {mode} | {len(f)} | {np.corrcoef(f[:, 0], pred[:, 0])[0, 1]:.3f} | {np.median(err):.2f} "
              f"| {np.mean(err < 2.0):.3f} | {np.median(np.abs(pred[:, 0])):.2f} |")


if __name__ == "__main__":
    main()
