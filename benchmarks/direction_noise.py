"""Consistency of the graph's camera translation directions (``factors/graph/direction_source.py``) on simulated
sequences: per camera keyframe pair (chosen as the graph chooses them, ``factors/direction_frontend.py``'s
``KeyframeDirections``, offered every camera frame), the measured direction against the ground truth's, and its
NEES under the measured covariance.

    python benchmarks/direction_noise.py data/suite_plus --split train [--condition benign] [--set KEY=VALUE ...]

The front end gets what the graph gives it: the gyro's rotation with the simulator's true gyro bias (the graph's is
an estimate) and the IMU on the camera clock by the simulator's true offset. Prints per sequence: pairs, the share
measured, the share lost (too few agreeing tracks), the median and p90 angle error (deg), mean NEES / 2 (1 =
consistent), the median NEES over the chi-square median (1 = a consistent core), the share above the 2-dof 95 %
chi-square bound (0.05 = consistent); then, pooled, the ``camera.direction.sigma_scale`` that would make each of
those consistent, scaling the whole covariance: the ``min_sigma_rad`` floor scales with it only once unclamped, so
rerun at the fitted value to confirm it. Use train and validation sequences only.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from hybrid_tio.core.config_tree import parse_key_values
from hybrid_tio.core.conventions import NS_PER_S, relative_pose
from hybrid_tio.core.manifest import tuning_sequences
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import interpolate_poses
from hybrid_tio.factors.baseline_config import FrontendConfig
from hybrid_tio.factors.direction_factor import tangent_basis
from hybrid_tio.factors.direction_frontend import KeyframeDirections
from hybrid_tio.factors.graph_config import graph_config_from_params
from hybrid_tio.factors.strapdown import gyro_rotation
from hybrid_tio.factors.time_offset import shift_imu
from hybrid_tio.factors.vio_frontend import to_gray

CHI2_2DOF_95 = 5.991
CHI2_2DOF_50 = 1.386


def _true_gyro_bias(seq: Sequence, offset_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(camera-clock stamps ns, (N,3) gyro bias) from the simulator's ``truth/imu_bias.csv`` (stamped in recorded
    IMU time, ``offset_s`` ahead of the camera clock), or a zero bias."""
    path = seq.root / "truth" / "imu_bias.csv"
    if not path.is_file():
        return np.array([0], np.int64), np.zeros((1, 3))
    a = np.loadtxt(path, delimiter=",", comments="#", ndmin=2)
    return a[:, 0].astype(np.int64) - int(round(offset_s * NS_PER_S)), a[:, 1:4]


def pair_errors(seq: Sequence, params: dict[str, str]) -> dict[str, np.ndarray]:
    """Per keyframe pair: ``angle`` (deg, nan when unmeasured), ``nees`` (nan when unmeasured), ``lost`` (bool)."""
    cfg = graph_config_from_params(params).camera
    stream, cam = getattr(seq, cfg.camera), getattr(seq.sensors, cfg.camera)
    offset = float((seq.truth or {}).get("time_offset_imu_s", 0.0))
    imu, gt = shift_imu(seq.imu, offset), seq.groundtruth_or_raise()
    bias_ns, bias = _true_gyro_bias(seq, offset)
    directions = KeyframeDirections(cam.K, FrontendConfig(), cfg.direction, cam.rate_hz)
    lo = max(int(gt.stamps_s[0] * NS_PER_S), int(imu.stamps_ns[0]))
    hi = min(int(gt.stamps_s[-1] * NS_PER_S), int(imu.stamps_ns[-1]))
    stamps = stream.stamps_ns[(stream.stamps_ns >= lo) & (stream.stamps_ns <= hi)]
    R_bc = cam.T_body_sensor[:3, :3]
    angle, nees, lost = [], [], []
    for t in stamps.tolist():
        t0 = directions.keyframe_ns
        R01 = np.eye(3)
        if t0 is not None:
            b = bias[min(int(np.searchsorted(bias_ns, t0)), len(bias) - 1)]
            R01 = R_bc.T @ gyro_rotation(imu, t0, t, b) @ R_bc
        m = directions.offer(t, lambda t=t: to_gray(stream.load(stream.index_at(t)), directions.frontend), R01)
        if m is None:
            continue
        lost.append(not m.tracking)
        T0, T1 = interpolate_poses(gt, np.array([t0, t]) / NS_PER_S) @ cam.T_body_sensor
        t_true = relative_pose(T0, T1)[:3, 3]
        if m.d is None or np.linalg.norm(t_true) < 1e-6:
            angle.append(np.nan)
            nees.append(np.nan)
            continue
        u = t_true / np.linalg.norm(t_true)
        e = tangent_basis(m.d).T @ u
        angle.append(float(np.degrees(np.arccos(np.clip(u @ m.d, -1.0, 1.0)))))
        nees.append(float(e @ np.linalg.solve(m.cov, e)))
    return {"angle": np.array(angle), "nees": np.array(nees), "lost": np.array(lost, bool)}


def _row(name: str, r: dict[str, np.ndarray]) -> str:
    ok = ~np.isnan(r["nees"])
    if not ok.any():
        return f"{name:24s} {len(ok):5d} {0.0:6.2f} {r['lost'].mean():6.2f}"
    a, n = r["angle"][ok], r["nees"][ok]
    return (f"{name:24s} {len(ok):5d} {ok.mean():6.2f} {r['lost'].mean():6.2f} {np.median(a):7.2f} "
            f"{np.percentile(a, 90):7.2f} {n.mean() / 2:7.2f} {np.median(n) / CHI2_2DOF_50:7.2f} "
            f"{np.mean(n > CHI2_2DOF_95):6.3f}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("suite", type=Path)
    parser.add_argument("--split", action="append", default=None, help="manifest split(s); default train")
    parser.add_argument("--platform", choices=["handheld", "robot"], default=None, help="only this platform")
    parser.add_argument("--condition", action="append", default=None, choices=["benign", "smoke", "dark", "poor"],
                        help="only sequences tagged with these conditions (simulated sequences carry one)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="graph config override, e.g. camera.direction.keyframe_s=0.2")
    args = parser.parse_args(argv)
    try:
        params = parse_key_values(args.overrides)
    except ValueError as exc:
        parser.error(f"--set {exc}")
    try:
        paths = tuning_sequences(args.suite, args.split)
    except ValueError as exc:
        print(f"direction_noise: {exc}", file=sys.stderr)
        return 2
    print(f"{'sequence':24s} {'pairs':>5s} {'meas':>6s} {'lost':>6s} {'med deg':>7s} {'p90 deg':>7s} "
          f"{'NEES/2':>7s} {'med/med':>7s} {'>95%':>6s}")
    pooled: list[dict[str, np.ndarray]] = []
    for path in paths:
        seq = Sequence.open(path)
        cam = graph_config_from_params(params).camera.camera
        if getattr(seq, cam) is None or (args.platform and seq.platform != args.platform) or (
                args.condition and not set(args.condition) & set(seq.tags)):
            continue
        r = pair_errors(seq, params)
        pooled.append(r)
        print(_row(seq.name, r), flush=True)
    if not pooled:
        print("direction_noise: no sequence with that camera", file=sys.stderr)
        return 2
    r = {k: np.concatenate([p[k] for p in pooled]) for k in pooled[0]}
    print(_row("all", r))
    n = r["nees"][~np.isnan(r["nees"])]
    if len(n):
        scale = float(graph_config_from_params(params).camera.direction.sigma_scale)
        print(f"sigma_scale for mean NEES/2 = 1: {scale * np.sqrt(n.mean() / 2):.3f}; "
              f"for the median NEES at the chi-square median: {scale * np.sqrt(np.median(n) / CHI2_2DOF_50):.3f}; "
              f"for the 95 % share at 0.05: {scale * np.sqrt(np.quantile(n, 0.95) / CHI2_2DOF_95):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
