"""How hard the simulated world is, in the ways that matter; prints one JSON object.

    python benchmarks/sim_hardness.py [--duration 60] [--scenario firefighter] [--seed 0]

Simulates one benign and one smoke sequence (same scenario, seed and motion) and reports, for each:
thermal versus RGB gradient energy (``image_stats.gradient_energy``, mean over frames), RGB and thermal
RMS contrast (std/mean) and the RGB luminance std (8-bit levels; std/mean alone rises when smoke darkens
the image into noise), the NUC freeze count (truth) and the number of bit-identical repeated thermal frames, and
the attitude drift of the raw gyro integrated over the camera span against the ground-truth rotation
(deg and deg/min; the per-sequence gyro bias must make it drift measurably).
"""
from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from hybrid_tio.core.conventions import so3_exp, so3_log
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import interpolate_poses
from hybrid_tio.sim.config import SimConfig
from hybrid_tio.sim.image_stats import frame_hash, frozen_runs, gradient_energy, rms_contrast
from hybrid_tio.sim.simulate import simulate_sequence


def gyro_drift_deg(seq: Sequence) -> float:
    """Angle (deg) between the raw-gyro-integrated attitude change and the GT's over the camera span."""
    off = int(round(seq.truth["time_offset_imu_s"] * 1e9))
    t0, t1 = int(seq.thermal.stamps_ns[0]), int(seq.thermal.stamps_ns[-1])
    imu = seq.imu.between(t0 + off, t1 + off)
    R = np.eye(3)
    dt = np.diff(imu.stamps_ns) / 1e9
    for w0, w1, h in zip(imu.gyro[:-1], imu.gyro[1:], dt):
        R = R @ so3_exp(0.5 * (w0 + w1) * h)
    ta, tb = (imu.stamps_ns[0] - off) / 1e9, (imu.stamps_ns[-1] - off) / 1e9
    Ta, Tb = interpolate_poses(seq.groundtruth, np.array([ta, tb]))
    return float(np.rad2deg(np.linalg.norm(so3_log((Ta[:3, :3].T @ Tb[:3, :3]).T @ R))))


def frame_stats(seq: Sequence, every: int) -> dict:
    """Mean gradient energy / RMS contrast of thermal and RGB frames, and the repeated thermal frames."""
    idx = range(0, len(seq.thermal), every)
    th = [seq.thermal.load(i) for i in idx]
    rgb = [seq.rgb.load(seq.rgb.index_at(int(seq.thermal.stamps_ns[i]))) for i in idx]
    runs = frozen_runs(frame_hash(seq.thermal.load(i)) for i in range(len(seq.thermal)))
    return {"thermal_gradient_energy": float(np.mean([gradient_energy(x) for x in th])),
            "rgb_gradient_energy": float(np.mean([gradient_energy(x) for x in rgb])),
            "thermal_rms_contrast": float(np.mean([rms_contrast(x) for x in th])),
            "rgb_rms_contrast": float(np.mean([rms_contrast(x) for x in rgb])),
            "rgb_luminance_std": float(np.mean([(x @ [0.299, 0.587, 0.114]).std() for x in rgb])),
            "rgb_mean_level": float(np.mean([x.mean() for x in rgb])),
            "frozen_thermal_runs": len(runs), "repeated_thermal_frames": int(sum(b - a for a, b in runs))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=60.0, help="sequence length, s")
    ap.add_argument("--scenario", default="firefighter")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--every", type=int, default=5, help="use every n-th frame for the image statistics")
    args = ap.parse_args()
    report: dict = {"scenario": args.scenario, "seed": args.seed, "duration_s": args.duration}
    with tempfile.TemporaryDirectory() as tmp:
        for condition in ("benign", "smoke"):
            cfg = SimConfig(scenario=args.scenario, condition=condition, duration_s=args.duration, seed=args.seed)
            seq = Sequence.open(simulate_sequence(cfg, Path(tmp) / condition, progress=False))
            drift = gyro_drift_deg(seq)
            report[condition] = {**frame_stats(seq, args.every), "nuc_freezes": len(seq.truth["nuc_freezes"]),
                                 "gyro_bias_deg_s": np.rad2deg(seq.truth["imu"]["gyro_bias"]).round(4).tolist(),
                                 "gyro_integral_error_deg": round(drift, 3),
                                 "gyro_drift_deg_per_min": round(drift * 60.0 / seq.duration_s, 3)}
    b, s = report["benign"], report["smoke"]
    report["thermal_over_rgb_gradient_energy_benign"] = b["thermal_gradient_energy"] / b["rgb_gradient_energy"]
    report["rgb_contrast_smoke_over_benign"] = s["rgb_rms_contrast"] / b["rgb_rms_contrast"]
    report["rgb_luminance_std_smoke_over_benign"] = s["rgb_luminance_std"] / b["rgb_luminance_std"]
    report["rgb_gradient_energy_smoke_over_benign"] = s["rgb_gradient_energy"] / b["rgb_gradient_energy"]
    report["thermal_contrast_smoke_over_benign"] = s["thermal_rms_contrast"] / b["thermal_rms_contrast"]
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
