"""The hybrid estimator on simulated motion: standstill, gaps, recovery, time offset, NEES consistency."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from hybrid_tio.core.conventions import R_from_euler, euler_from_R, inv_T, s_to_ns, se3_log
from hybrid_tio.core.sequence import ImuData
from hybrid_tio.core.trajectory import Trajectory
from hybrid_tio.eval.calibration import state_errors
from hybrid_tio.factors.graph.fusion import fuse
from hybrid_tio.factors.graph_config import GraphConfig, TimeOffsetConfig, graph_config_from_params
from hybrid_tio.factors.oracle import oracle_relative_poses
from hybrid_tio.factors.smoother import KeyframeSmoother
from hybrid_tio.factors.time_offset import estimate_time_offset, shift_imu
from hybrid_tio.sim.inertial import ImuConfig, imu_from_trajectory, imu_sensor
from hybrid_tio.sim.motion import PoseSpline

BASE_S = 10.0  # sequences start at 10 s so that shifted IMU stamps stay positive


def scenario(seed: int, duration_s: float = 6.0, hold_s: float = 1.2, tail_hold_s: float = 0.0, offset_s: float = 0.0,
             rate_hz: float = 200.0, cam_hz: float = 10.0, motion: float = 1.0):
    """Random smooth motion standing still for ``hold_s`` at the start (and ``tail_hold_s`` at the end),
    a noisy biased IMU (recorded stamps = true + ``offset_s``) and camera-rate ground truth."""
    rng = np.random.default_rng(seed)
    dt = 0.2
    n = int(round(duration_s / dt)) + 1
    pos = np.cumsum(rng.normal(0, 0.12 * motion, (n, 3)), axis=0)
    rpy = np.cumsum(rng.normal(0, 0.06 * motion, (n, 3)), axis=0)
    h, e = int(round(hold_s / dt)), int(round(tail_hold_s / dt))
    pos[:h], rpy[:h] = pos[h], rpy[h]
    if e:
        pos[n - e:], rpy[n - e:] = pos[n - e - 1], rpy[n - e - 1]
    spl = PoseSpline.from_samples(np.arange(n) * dt, pos, rpy)
    t_imu = np.arange(0.0, spl.t_end, 1.0 / rate_hz)
    cfg = ImuConfig()
    s = imu_from_trajectory(spl, t_imu, cfg, rng)
    imu = ImuData(s_to_ns(t_imu + BASE_S + offset_s), s.gyro, s.accel)
    t_cam = np.arange(0.0, spl.t_end - 1e-9, 1.0 / cam_hz)
    gt = Trajectory(t_cam + BASE_S, spl.poses(t_cam))
    return imu, imu_sensor(cfg, rate_hz), gt, spl, rng


def oracle(gt: Trajectory, rng, s_rot=0.002, s_trans=0.005):
    return oracle_relative_poses(gt, s_to_ns(gt.stamps_s), s_rot, s_trans, rng)


def gauge_errors(states, gt: Trajectory) -> np.ndarray:
    """(K, 6) errors Log(T_est^-1 T_gt) at the states' stamps, the estimate moved into the ground truth's
    world in yaw and position at the first state (the gauge the priors pin)."""
    est = Trajectory(np.array([s.t_ns / 1e9 for s in states]), np.array([s.pose for s in states]))
    e, idx = state_errors(est, gt, est.stamps_s, "yaw")
    assert len(idx) == len(states)
    return e


def test_static_sequence_keeps_velocity_zero():
    imu, sensor, gt, _, rng = scenario(0, duration_s=4.0, hold_s=4.0)
    res = fuse(imu, sensor, oracle(gt, rng), GraphConfig())
    vel = np.array([s.vel for s in res.states])
    assert np.abs(vel).max() < 5e-3
    err = gauge_errors(res.states, gt)
    assert np.abs(err[:, 3:]).max() < 5e-3
    zupt = [e for e in res.events if e.type == "zupt"]
    assert len(zupt) == 1
    assert zupt[0].t_s == pytest.approx(gt.stamps_s[0]) and zupt[0].t_end_s == pytest.approx(gt.stamps_s[-1])


def test_standstill_does_not_stick_at_motion_start():
    imu, sensor, gt, spl, _ = scenario(1, duration_s=8.0, hold_s=4.0)  # long pause, then motion
    cfg = GraphConfig()
    res = fuse(imu, sensor, [], cfg)  # IMU only: nothing but the detector can release the standstill
    zupt = [e for e in res.events if e.type == "zupt"]
    t_move = BASE_S + 4.0 - 0.6  # the spline leaves the held samples about half its support early
    speed = np.linalg.norm(spl.kinematics(np.array([s.t_ns / 1e9 - BASE_S for s in res.states])).v, axis=1)
    first_moving = BASE_S + np.array([s.t_ns / 1e9 - BASE_S for s in res.states])[np.argmax(speed > 0.02)]
    assert zupt[0].t_end_s <= first_moving + 0.21
    assert zupt[0].t_end_s >= t_move - 0.5
    # after motion starts the velocity follows the truth for the next second of IMU-only fusion
    t = np.array([s.t_ns / 1e9 for s in res.states])
    sel = (t > first_moving) & (t < first_moving + 1.0)
    v_true = spl.kinematics(t[sel] - BASE_S).v
    v_est = np.array([s.vel for s in res.states])[sel]
    R = R_from_euler([0.0, 0.0, euler_from_R(gt.poses[0][:3, :3])[2]])
    assert np.abs(v_est @ R.T - v_true).max() < 0.05


def test_short_gap_bridged_long_gap_cut_with_events():
    imu, sensor, gt, _, rng = scenario(2, duration_s=6.0)
    keep = np.ones(len(imu), bool)
    keep[500:520] = False  # 0.1 s
    keep[800:940] = False  # 0.7 s
    gapped = ImuData(imu.stamps_ns[keep], imu.gyro[keep], imu.accel[keep])
    res = fuse(gapped, sensor, oracle(gt, rng), GraphConfig())
    kinds = [e.type for e in res.events]
    assert kinds.count("imu_gap_bridged") == 1 and kinds.count("imu_gap_cut") == 1
    cut = next(e for e in res.events if e.type == "imu_gap_cut")
    assert cut.t_end_s - cut.t_s == pytest.approx(0.705, abs=1e-6)
    t = np.array([st.t_ns for st in res.states])
    inside = (s_to_ns(gt.stamps_s) > s_to_ns(cut.t_s)) & (s_to_ns(gt.stamps_s) < s_to_ns(cut.t_end_s))
    assert len(res.states) == len(gt) - inside.sum() and inside.sum() == 7  # keyframes without IMU are skipped
    assert t[-1] == s_to_ns(gt.stamps_s[-1])  # the run goes on after the cut
    assert np.all(np.isfinite([s.pose_cov for s in res.states]))
    assert "recovery" not in kinds and "relpose_gated" not in kinds  # the restart is well posed, its factors used
    # after the cut the absolute pose is only as good as the re-initialisation prior says, the motion is good
    is_post = np.array([st.t_ns > s_to_ns(cut.t_end_s) for st in res.states])
    post = [st for st, p in zip(res.states, is_post) if p]
    err = gauge_errors(res.states, gt)[is_post]
    for e, st in zip(err, post):
        assert e[3:] @ np.linalg.solve(st.pose_cov[3:, 3:], e[3:]) < chi2.ppf(0.999, 3)
    gt_post = np.array([gt.poses[int(np.argmin(np.abs(gt.stamps_s - st.t_ns / 1e9)))] for st in post])
    for a, b_, ga, gb in zip(post[:-1], post[1:], gt_post[:-1], gt_post[1:]):
        d = se3_log(inv_T(inv_T(a.pose) @ b_.pose) @ inv_T(ga) @ gb)
        assert np.abs(d[3:]).max() < 0.01


def test_forced_smoother_exception_recovers_and_run_continues(monkeypatch):
    imu, sensor, gt, _, rng = scenario(3, duration_s=5.0)
    calls = {"n": 0}
    original = KeyframeSmoother._isam_update

    def flaky(self, graph, values, stamps, remove):
        calls["n"] += 1
        if calls["n"] == 20:
            raise RuntimeError("Indeterminant linear system detected while working near variable x19")
        return original(self, graph, values, stamps, remove)

    monkeypatch.setattr(KeyframeSmoother, "_isam_update", flaky)
    res = fuse(imu, sensor, oracle(gt, rng), GraphConfig())
    rec = [e for e in res.events if e.type == "recovery"]
    assert len(rec) == 1 and "Indeterminant" in rec[0].message
    assert len(res.states) == len(gt)
    err = gauge_errors(res.states, gt)
    assert np.abs(err[:, 3:]).max() < 0.2  # re-initialised from the last good estimate, not from scratch


def test_time_offset_within_20ms():
    imu, _, gt, _, rng = scenario(4, duration_s=12.0, offset_s=1.5, motion=1.5)
    meas = oracle(gt, rng, s_rot=0.003)
    est = estimate_time_offset(meas, imu, TimeOffsetConfig())
    assert est.observable
    assert est.offset_s == pytest.approx(1.5, abs=0.02)
    assert est.span_s == (meas[-1].t1_ns - meas[0].t0_ns) / 1e9
    shifted = shift_imu(imu, est.offset_s)
    assert abs(int(shifted.stamps_ns[0]) - s_to_ns(BASE_S)) < s_to_ns(0.02)
    # a standstill gives no rotation: the offset is unobservable and reported as such
    imu_s, _, gt_s, _, rng_s = scenario(5, duration_s=4.0, hold_s=4.0, offset_s=1.5)
    flat = estimate_time_offset(oracle(gt_s, rng_s), imu_s, TimeOffsetConfig())
    assert not flat.observable and flat.offset_s == 0.0


def test_fused_nees_consistent_over_oracle_runs():
    """Backend consistency: final-keyframe NEES (rotation and position, 3 dof each) over independent
    runs lies inside the two-sided 99 % chi-square bounds of its mean."""
    runs = 24
    e_rot, e_pos = [], []
    for seed in range(runs):
        imu, sensor, gt, _, rng = scenario(100 + seed, duration_s=5.0)
        res = fuse(imu, sensor, oracle(gt, rng), GraphConfig())
        d = gauge_errors(res.states, gt)[-1]
        P = res.states[-1].pose_cov
        e_rot.append(d[:3] @ np.linalg.solve(P[:3, :3], d[:3]))
        e_pos.append(d[3:] @ np.linalg.solve(P[3:, 3:], d[3:]))
    lo, hi = chi2.ppf([0.005, 0.995], 3 * runs) / runs
    assert lo < np.mean(e_rot) < hi, (np.mean(e_rot), lo, hi)
    assert lo < np.mean(e_pos) < hi, (np.mean(e_pos), lo, hi)


def test_moving_start_gets_a_wide_tilt_prior_and_converges():
    imu, sensor, gt, _, rng = scenario(6, duration_s=6.0, hold_s=0.0, motion=1.5)
    # keys reported one by one at 1 s of age (no batches, which would report key 0 at the first 3 s bucket)
    cfg = graph_config_from_params({"smoother.output_delay_s": 1.0, "smoother.marginalize_every_s": 0.0})
    res = fuse(imu, sensor, oracle(gt, rng), cfg)
    init = next(e for e in res.events if e.type == "init")
    assert init.details["stationary"] is False
    assert np.sqrt(res.states[0].pose_cov[0, 0]) > 0.005  # the wide prior, shrunk by the first second of data
    err = gauge_errors(res.states, gt)
    R = res.states[-1].pose[:3, :3]
    tilt = (R @ err[-1, :3])[:2]  # world x/y components of the final attitude error
    tilt_cov = (R @ res.states[-1].pose_cov[:3, :3] @ R.T)[:2, :2]
    assert np.abs(tilt).max() < 0.01  # tilt recovered from the motion
    assert tilt @ np.linalg.solve(tilt_cov, tilt) < chi2.ppf(0.999, 2)


def test_chi2_gate_reopens_instead_of_locking_out_every_measurement():
    """An accelerometer step the bias model cannot follow makes the IMU prediction drift: the gate then
    rejects good measurements. Without reopening it rejects all of them for the rest of the run (the
    estimate goes IMU-only and diverges); with it the measurements pull the estimate back."""
    from hybrid_tio.core.config_tree import with_overrides

    imu, sensor, gt, _, rng = scenario(8, duration_s=8.0)
    accel = imu.accel.copy()
    accel[imu.stamps_ns / 1e9 - BASE_S > 3.0, 0] += 1.5
    stepped = ImuData(imu.stamps_ns, imu.gyro, accel)
    meas = oracle(gt, rng)
    errors = {}
    for n in (3, 10**6):
        res = fuse(stepped, sensor, meas, with_overrides(GraphConfig(), {"relpose.gate_max_consecutive": n}))
        errors[n] = np.abs(gauge_errors(res.states, gt)[:, 3:]).max()
        reopened = [e for e in res.events if e.type == "relpose_gate_reopened"]
        assert (len(reopened) > 0) == (n == 3)
    assert errors[3] < 2.0 < 10.0 < errors[10**6]
