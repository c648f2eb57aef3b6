"""Figures and figures-of-merit of four simulator fidelity effects; writes PNGs and prints one JSON object.

    python benchmarks/sim_fidelity.py [--out runs/sim_fidelity]

* ``stance.png``: foot-IMU specific force (g) and foot speed over a few strides of a 1 m/s walk, with the default
  gait (stance micro-motion, heel-strike shocks) and with both switched off (the exactly still stance of before);
  JSON: heel-strike peaks over every landing and the foot's speed and offset from its footprint while flat.
* ``bolometer_smear.png``: one thermal frame of the office scene while the camera yaws at 100 deg/s, rendered with
  the lag integrated over the frame's rotation and without, and a row profile; JSON: the mean shift of the image
  content (px) against omega * (the lag kernel's mean delay) * focal length, and how much edge energy is left.
* ``robot_vibration.png``: vertical specific force and roll rate of the robot body minus those of its floor track
  (the vibration alone) over a drive with a stop, and the vibration's amplitude spectrum; JSON: RMS while driving
  and at rest.
* ``foot_clock_offset.png``: a hand-held sequence simulated with ``foot_imu_time_offset_s = 0.35``: the
  cross-correlation of the foot gyro's norm (recorded stamps) with the true foot rotation rate (from
  ``truth/foot_groundtruth.tum``) against the lag; JSON: the lag of its peak.
"""
from __future__ import annotations

import argparse
import json
import tempfile
from itertools import pairwise
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from hybrid_tio.core.conventions import GRAVITY, R_from_euler, make_T, so3_log
from hybrid_tio.core.sensors import CameraSensor
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import read_tum
from hybrid_tio.sim.config import R_BODY_CAM, CameraRigConfig, SimConfig
from hybrid_tio.sim.foot import GaitConfig, simulate_gait
from hybrid_tio.sim.inertial import ideal_imu
from hybrid_tio.sim.motion import RobotConfig, generate_robot, walk_straight
from hybrid_tio.sim.raycast import cast
from hybrid_tio.sim.scene import build_scene
from hybrid_tio.sim.simulate import simulate_sequence
from hybrid_tio.sim.thermal_camera import ThermalCamera, ThermalCameraConfig

STILL = GaitConfig(stance_sway_m=0.0, stance_roll_deg=0.0, heel_strike_g=0.0)
ROUTE = np.array([[0, 0], [25, 0], [25, 8], [3, 8], [3, 2], [25, 2]], float)


def stance(out: Path) -> dict:
    walk = walk_straight(20.0, 1.0)
    feet = {name: simulate_gait(walk, cfg, np.random.default_rng(0)) for name, cfg in
            (("default", GaitConfig()), ("still (before)", STILL))}
    foot = feet["default"]
    t = np.arange(foot.t_start + 0.01, foot.t_end - 0.01, 0.0005)
    flat = np.zeros(len(t), bool)
    for a, b in foot.stance:
        flat |= (t >= a) & (t <= b)
    fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    win = (t > 8.0) & (t < 10.0)
    for name, trj in feet.items():
        _, f = ideal_imu(trj, t)
        ax[0].plot(t[win], np.linalg.norm(f[win], axis=1) / GRAVITY, label=name, lw=0.8)
        ax[1].semilogy(t[win], np.linalg.norm(trj.kinematics(t[win]).v, axis=1) + 1e-6, label=name, lw=0.8)
    for a, b in foot.stance:
        if b > 8.0 and a < 10.0:
            for x in ax:
                x.axvspan(max(a, 8.0), min(b, 10.0), color="0.9", lw=0)
    ax[0].set_ylabel("|specific force|, g")
    ax[1].set_ylabel("foot speed, m/s")
    ax[1].set_xlabel("time, s (grey: stance)")
    ax[0].legend(loc="upper right")
    fig.suptitle("Foot IMU in stance: micro-motion and heel-strike shocks")
    fig.tight_layout()
    fig.savefig(out / "stance.png", dpi=110)
    plt.close(fig)
    _, f = ideal_imu(foot, t)
    k = foot.kinematics(t)
    shock = np.linalg.norm(f - [0.0, 0.0, GRAVITY], axis=1) / GRAVITY
    peaks = [float(shock[(t >= a) & (t < a + 0.06)].max()) for a in foot.swings[:, 1] if a + 0.06 < t[-1]]
    late = np.zeros(len(t), bool)  # flat, after the shock has rung out
    for a, b in foot.stance[1:]:
        late |= (t > a + 0.06) & (t <= b)
    i = np.searchsorted(foot._stance_bounds[:, 0], t[late], side="right") - 1
    offset = np.linalg.norm(k.p[late] - foot.footprints[i], axis=1)
    return {"heel_strike_peak_g": {"median": round(float(np.median(peaks)), 2), "min": round(min(peaks), 2),
                                   "max": round(max(peaks), 2), "landings": len(peaks)},
            "flat_foot_speed_mm_s": {"median": round(1e3 * float(np.median(np.linalg.norm(k.v[late], axis=1))), 2),
                                     "max_after_shock": round(1e3 * float(np.linalg.norm(k.v[late], axis=1).max()), 1)},
            "flat_foot_offset_from_footprint_mm": {"rms": round(1e3 * float(np.sqrt(np.mean(offset**2))), 2),
                                                   "max": round(1e3 * float(offset.max()), 2)},
            "still_stance_speed_max_m_s": float(max(np.linalg.norm(feet["still (before)"].kinematics(t[flat]).v,
                                                                   axis=1)))}


def bolometer_smear(out: Path) -> dict:
    scene = build_scene("office", np.random.default_rng(21))
    route = scene.route(np.random.default_rng(22), 40.0)
    w, h = 128, 96
    f = 0.5 * w / np.tan(np.deg2rad(45.0) / 2)
    sensor = CameraSensor(rate_hz=15.0, width=w, height=h, intrinsics=[f, f, (w - 1) / 2, (h - 1) / 2])
    omega, t1 = np.deg2rad(100.0), 2.0
    yaw0 = float(np.arctan2(*(route[1] - route[0])[::-1]))
    pos = np.array([route[0][0], route[0][1], 1.5])

    def R_at(times):  # turning left at omega, through yaw0 at t1
        return np.array([R_from_euler(np.array([0.0, 0.0, yaw0 + omega * (t - t1)])) @ R_BODY_CAM for t in times])

    # no noise or fixed pattern: they are the same in both renders and would hide the difference
    cfg = ThermalCameraConfig(netd_k=0.0, fpn_gain_std=0.0, fpn_offset_std_counts=0.0, column_stripe_std_counts=0.0,
                              vignetting_counts=0.0, dead_pixel_fraction=0.0, hot_pixel_fraction=0.0)
    frames = {}
    for name, rot in (("lag over the frame's rotation", R_at), ("no smear (before)", None)):
        cam = ThermalCamera(cfg, sensor, np.random.default_rng(0), 10.0)
        for t in (t1 - 1 / 15, t1):  # the frame before fills the lag state
            hit = cast(scene, make_T(R_at([t])[0], pos), sensor.K, w, h, t)
            img = cam.render(t, hit, scene, 0.0, rot)
        frames[name] = img.astype(np.float64)
    smeared, sharp = frames.values()
    # mean content shift on the middle row: the centroid of the hot object above a linear background (a smear by a
    # kernel conserves the excess and moves its centroid by the kernel's mean)
    cols = np.arange(w, dtype=np.float64)
    sel = (cols >= 25) & (cols <= 85)

    def centroid(row: np.ndarray) -> float:
        bg = np.interp(cols, [27.0, 83.0], [row[25:30].mean(), row[81:86].mean()])
        excess = (row - bg)[sel]
        return float(np.sum(cols[sel] * excess) / np.sum(excess))

    shift = centroid(smeared[h // 2]) - centroid(sharp[h // 2])
    gs, gp = np.diff(smeared, axis=1), np.diff(sharp, axis=1)
    cam = ThermalCamera(cfg, sensor, np.random.default_rng(0), 10.0)
    off, wts = cam.lag_bins(1 / 15)
    expected = float(-f * omega * np.sum(off * wts) / np.sum(wts))
    fig, ax = plt.subplots(1, 3, figsize=(12, 3.4))
    for a, (name, img) in zip(ax[:2], frames.items()):
        a.imshow(img, cmap="inferno")
        a.set_title(name, fontsize=9)
        a.axis("off")
    ax[2].plot(sharp[h // 2], label="no smear (before)", lw=0.9)
    ax[2].plot(smeared[h // 2], label="lag over rotation", lw=0.9)
    ax[2].set_xlabel("column, px (middle row)")
    ax[2].set_ylabel("counts")
    ax[2].legend(fontsize=8)
    fig.suptitle(f"Bolometer lag (tau = 10 ms) while yawing at 100 deg/s: mean content shift {shift:+.1f} px "
                 f"(omega tau f: {expected:+.1f} px)")
    fig.tight_layout()
    fig.savefig(out / "bolometer_smear.png", dpi=110)
    plt.close(fig)
    return {"yaw_rate_deg_s": 100.0, "mean_content_shift_px": round(shift, 2), "expected_shift_px": round(expected, 2),
            "edge_energy_ratio_smeared_to_sharp": round(float(np.sum(gs**2) / np.sum(gp**2)), 3)}


def robot_vibration(out: Path) -> dict:
    cfg = RobotConfig(pause_probability=0.5)
    drive = generate_robot(ROUTE, 60.0, cfg, np.random.default_rng(7))
    t = np.arange(0.5, 59.5, 0.005)
    gyro, fb = ideal_imu(drive.body, t)
    gyro0, f0 = ideal_imu(drive.ground, t)
    dv, dw = fb - f0, gyro - gyro0
    speed = np.linalg.norm(drive.ground.kinematics(t).v, axis=1)
    moving, rest = speed > cfg.vibration_speed_mps, speed < 1e-6
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.4))
    ax[0].plot(t, dv[:, 2], lw=0.4, label="vertical specific force, m/s^2")
    ax[0].plot(t, 10 * dw[:, 0], lw=0.4, label="roll rate x 10, rad/s")
    ax[0].plot(t, speed, "k", lw=1.0, label="speed, m/s")
    ax[0].set_xlabel("time, s")
    ax[0].legend(fontsize=7, loc="upper right")
    sel = moving & (t > 5.0)
    seg = dv[sel, 2][: 2 ** int(np.log2(sel.sum()))]
    freq = np.fft.rfftfreq(len(seg), 0.005)
    ax[1].semilogy(freq, np.abs(np.fft.rfft(seg)) * 2 / len(seg), lw=0.6)
    ax[1].set_xlim(0, 60)
    ax[1].set_xlabel("frequency, Hz")
    ax[1].set_ylabel("amplitude, m/s^2")
    fig.suptitle("Robot chassis vibration (body minus floor track)")
    fig.tight_layout()
    fig.savefig(out / "robot_vibration.png", dpi=110)
    plt.close(fig)

    def rms(x: np.ndarray) -> list[float]:
        return [round(float(v), 4) for v in np.sqrt(np.mean(x**2, axis=0))]

    return {"driving_accel_rms_m_s2": rms(dv[moving]), "driving_gyro_rms_rad_s": rms(dw[moving]),
            "at_rest_accel_max_m_s2": float(np.abs(dv[rest]).max()) if rest.any() else None}


def foot_clock_offset(out: Path) -> dict:
    offset = 0.35
    cfg = SimConfig(duration_s=12.0, seed=5, foot_imu_time_offset_s=offset,
                    cameras=CameraRigConfig(width=16, height=12, thermal_rate_hz=2.0, write_rgb=False))
    with tempfile.TemporaryDirectory() as tmp:
        seq = Sequence.open(simulate_sequence(cfg, Path(tmp) / "seq", progress=False))
        gt = read_tum(seq.root / "truth" / "foot_groundtruth.tum")
        imu = seq.foot_imu
        recorded = imu.stamps_ns * 1e-9
        gyro = np.linalg.norm(imu.gyro, axis=1)
        R = gt.poses[:, :3, :3]
        rate_true = np.array([np.linalg.norm(so3_log(a.T @ b)) for a, b in pairwise(R)]) / np.diff(gt.stamps_s)
        t_true = 0.5 * (gt.stamps_s[1:] + gt.stamps_s[:-1])
        recorded_offset = seq.truth["foot_imu"]["time_offset_s"]
    lags = np.arange(-0.6, 0.6001, 0.005)
    z = (rate_true - rate_true.mean()) / rate_true.std()
    corr = []
    for lag in lags:  # correlation of the true rate with the gyro read at true time + lag (recorded clock)
        g = np.interp(t_true + lag, recorded, gyro)
        corr.append(float(np.mean(z * (g - g.mean()) / g.std())))
    best = float(lags[int(np.argmax(corr))])
    fig, ax = plt.subplots(figsize=(6, 3.2))
    ax.plot(lags, corr)
    ax.axvline(offset, color="k", ls="--", lw=0.8, label=f"configured {offset} s")
    ax.set_xlabel("lag, s (recorded foot-IMU stamp - true time)")
    ax.set_ylabel("correlation")
    ax.legend(fontsize=8)
    ax.set_title(f"Foot IMU on its own clock: correlation peak at {best:+.3f} s", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "foot_clock_offset.png", dpi=110)
    plt.close(fig)
    return {"configured_s": offset, "truth_foot_imu_time_offset_s": recorded_offset, "correlation_peak_lag_s": best}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("runs/sim_fidelity"), help="folder for the PNGs")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    result = {"stance": stance(args.out), "bolometer_smear": bolometer_smear(args.out),
              "robot_vibration": robot_vibration(args.out), "foot_clock_offset": foot_clock_offset(args.out),
              "figures": sorted(str(p) for p in args.out.glob("*.png"))}
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
