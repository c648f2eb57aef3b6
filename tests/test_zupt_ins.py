"""ZUPT-aided INS: error-state Jacobian against finite differences, the ZUPT update, accuracy on a
simulated foot walk with a long stop (<= 1 % of distance), and bad input (no foot IMU)."""
import numpy as np
import pytest

from hybrid_tio.app.runner import RunOptions, run
from hybrid_tio.core.conventions import GRAVITY, R_from_euler, euler_from_R, skew, so3_exp
from hybrid_tio.core.errors import DataError
from hybrid_tio.core.sensors import CameraSensor, Radiometry, Sensors
from hybrid_tio.core.sequence import ImuData, Sequence
from hybrid_tio.core.trajectory import Trajectory
from hybrid_tio.core.writer import SequenceWriter
from hybrid_tio.factors import zupt_ins as zi
from hybrid_tio.factors import zv_detectors as zv
from hybrid_tio.factors.baseline_config import EkfConfig, ZuptConfig
from hybrid_tio.factors.strapdown import mechanise_step, output_stamps, static_init
from hybrid_tio.sim.foot import GaitConfig, simulate_gait
from hybrid_tio.sim.inertial import ImuConfig, imu_from_trajectory, imu_sensor
from hybrid_tio.sim.motion import WalkerConfig, generate_walker

RATE = 200.0
SENSOR = imu_sensor(ImuConfig(), RATE)


def test_transition_matches_finite_differences():
    """F's velocity/attitude and velocity/accel-bias blocks equal the numerical derivative of one step."""
    R, v, p = R_from_euler(np.array([0.2, -0.1, 0.7])), np.array([0.3, -0.2, 0.1]), np.zeros(3)
    w, f, dt = np.array([0.5, -1.0, 0.3]), np.array([1.0, 2.0, 9.0]), 0.005
    _, v1, _, f_w = mechanise_step(R, v, p, w, f, dt)
    F = zi.error_transition(R, f_w, dt)
    eps = 1e-6
    for i in range(3):
        d = np.zeros(3)
        d[i] = eps
        _, v_th, _, _ = mechanise_step(so3_exp(d) @ R, v, p, w, f, dt)  # attitude error (world frame)
        _, v_ba, _, _ = mechanise_step(R, v, p, w, f - d, dt)  # accel bias error: f_meas - (b + db)
        # F is first order: it uses the start attitude where the step uses the mid-step one (O(|w| dt^2))
        tol = np.linalg.norm(w) * dt * dt
        np.testing.assert_allclose((v_th - v1) / eps, F[zi.V, zi.TH][:, i], atol=tol)
        np.testing.assert_allclose((v_ba - v1) / eps, F[zi.V, zi.BA][:, i], atol=tol)
    np.testing.assert_allclose(F[zi.V, zi.TH], -skew(f_w) * dt)


def test_zupt_update_pulls_velocity_to_zero():
    from filterpy.kalman import update

    P = zi.initial_covariance(EkfConfig())
    P[zi.V, zi.V] = np.eye(3) * 1.0
    v_hat = np.array([0.5, -0.2, 0.1])
    dx, P1 = update(np.zeros(15), P, -v_hat, np.eye(3) * 1e-4, zi.H_ZUPT)
    np.testing.assert_allclose(v_hat + dx[zi.V], 0.0, atol=1e-3)
    assert np.all(np.diag(P1)[zi.V] < 1.1e-4)


@pytest.fixture(scope="module")
def foot_walk():
    rng = np.random.default_rng(5)
    route = np.array([[0, 0], [8, 0], [8, 5], [0, 5]], float)
    wc = WalkerConfig(pause_probability=0.0)
    mot = generate_walker(route, 30.0, wc, rng)
    # no heel-strike shocks: sampled at 200 Hz they leave velocity errors that the EKF's zero-velocity updates take
    # seconds to remove; this test is about the long stop (micro-motion stays on)
    foot = simulate_gait(mot.ground, GaitConfig(heel_strike_g=0.0), rng)
    t = np.arange(foot.t_start, foot.t_end, 1 / RATE)
    s = imu_from_trajectory(foot, t, ImuConfig(), rng)
    # a 12 s stop in the middle: hold the foot still (truth and IMU), shifting the rest later
    k = int(np.searchsorted(t, foot.stance[len(foot.stance) // 2][0] + 0.1))
    n_hold = int(12 * RATE)
    # the reading of a foot at rest in the pose at t[k] (a stance sample itself carries the simulated micro-motion)
    w0, f0 = np.zeros((1, 3)), foot.poses(t[k:k + 1])[0, :3, :3].T @ [0.0, 0.0, GRAVITY]
    sg, sa = zv.sample_sigmas(SENSOR.accel_noise_density, SENSOR.gyro_noise_density, RATE)[::-1]
    hold_g = w0 + s.gyro_bias[k] + rng.normal(0, sg, (n_hold, 3))
    hold_a = f0 + s.accel_bias[k] + rng.normal(0, sa, (n_hold, 3))
    gyro = np.concatenate([s.gyro[:k], hold_g, s.gyro[k:]])
    accel = np.concatenate([s.accel[:k], hold_a, s.accel[k:]])
    tt = np.arange(len(gyro)) / RATE + t[0]
    t_src = np.where(tt < t[k], tt, np.maximum(tt - n_hold / RATE, t[k]))
    poses = foot.poses(t_src)
    truth = np.zeros(len(tt), bool)
    for a, b in foot.stance:
        truth[(t_src >= a) & (t_src < b)] = True
    return ImuData((tt * 1e9).astype(np.int64), gyro, accel), poses, truth, (t[k], t[k] + 12.0)


def test_walk_with_long_stop_is_accurate(foot_walk):
    imu, poses, truth, stop = foot_walk
    cfg = ZuptConfig()
    sa, sg = zv.resolve_sigmas(cfg.detector, SENSOR.accel_noise_density, SENSOR.gyro_noise_density, RATE)
    _, mask = zv.detect(imu.accel, imu.gyro, RATE, sa, sg, cfg.detector)
    p, r = zv.precision_recall(mask, truth)
    assert p > 0.98 and r > 0.95
    t = imu.stamps_ns * 1e-9
    in_stop = (t > stop[0] + 0.2) & (t < stop[1] - 0.2)
    assert mask[in_stop].all()
    init = static_init(imu, SENSOR, cfg.init, "foot")
    out_ns = output_stamps(imu.stamps_ns[init.index], imu.stamps_ns[-1], 50.0)
    res = zi.run_filter(imu, SENSOR, mask, init, out_ns, cfg.ekf)
    k = np.searchsorted(imu.stamps_ns, res["t_ns"])
    gt = poses[k]
    yaw0 = euler_from_R(gt[0, :3, :3])[2] - euler_from_R(res["R"][0])[2]
    Rz = R_from_euler(np.array([0.0, 0.0, yaw0]))
    est = (res["p"] - res["p"][0]) @ Rz.T + gt[0, :3, 3]
    dist = np.linalg.norm(np.diff(gt[:, :2, 3], axis=0), axis=1).sum()
    final = np.linalg.norm(est[-1, :2] - gt[-1, :2, 3])
    assert dist > 15.0
    assert final < 0.01 * dist, (final, dist)
    # roll/pitch are observable: the foot is flat in stance and the INS agrees
    assert np.all(np.abs(euler_from_R(res["R"][-1])[:2]) < 0.02)
    # velocity stays at zero through the stop: no drift while stationary
    ts = res["t_ns"] * 1e-9
    still = (ts > stop[0] + 0.2) & (ts < stop[1] - 0.2)
    assert np.max(np.linalg.norm(res["v"][still], axis=1)) < 0.02
    # yaw is unobservable: its sigma never shrinks below the initial value and grows over time
    assert res["sigma"][-1, 8] > res["sigma"][0, 8]


def write_foot_sequence(root, imu: ImuData, poses: np.ndarray, with_foot: bool = True):
    sensors = Sensors(thermal=CameraSensor(rate_hz=2.0, width=8, height=6, intrinsics=[8.0, 8.0, 4.0, 3.0],
                                           radiometry=Radiometry()),
                      imu=SENSOR, foot_imu=SENSOR if with_foot else None)
    w = SequenceWriter(root, name="foot", platform="handheld", sensors=sensors)
    for tf in imu.stamps_ns[::100]:
        w.add_frame("thermal", int(tf), np.full((6, 8), 20000, np.uint16))
    w.write_imu("imu", imu.stamps_ns, imu.gyro, imu.accel)
    if with_foot:
        w.write_imu("foot_imu", imu.stamps_ns, imu.gyro, imu.accel)
    w.write_groundtruth(Trajectory(imu.stamps_ns[::10] * 1e-9, poses[::10]))
    return w.close(tags=["test"])


def test_runner_and_missing_foot_imu(tmp_path, foot_walk):
    imu, poses, _, _ = foot_walk
    n = int(12 * RATE)  # first 12 s keep the test quick
    short = ImuData(imu.stamps_ns[:n], imu.gyro[:n], imu.accel[:n])
    root = write_foot_sequence(tmp_path / "seq", short, poses[:n])
    rec = run("zupt", root, tmp_path / "out", RunOptions(params={"detector.detector": "shoe", "output_rate_hz": 25.0}))
    assert rec["status"] == "ok" and rec["detector"] == "shoe"
    assert rec["stance_phases"] >= 5
    assert any(e["type"] == "static_init" for e in rec["events"])
    n_rows = len((tmp_path / "out" / "trajectory.tum").read_text().splitlines())
    assert abs(n_rows - 25 * (short.stamps_ns[-1] - short.stamps_ns[0]) * 1e-9) < 60
    bare = write_foot_sequence(tmp_path / "bare", short, poses[:n], with_foot=False)
    with pytest.raises(DataError, match=r"foot_imu.*needs a foot-mounted IMU"):
        zi.estimate_zupt(Sequence.open(bare), RunOptions())


def test_simulated_handheld_sequence(tmp_path):
    """End to end on the project's simulator: detector vs truth/stance.csv, INS vs the foot truth,
    and the foot track vs the body's ground truth (horizontal, a 0.1-0.3 m offset remains)."""
    from dataclasses import replace

    from hybrid_tio.core.trajectory import read_tum
    from hybrid_tio.eval.metrics import evaluate_result
    from hybrid_tio.sim.config import CameraRigConfig, SimConfig
    from hybrid_tio.sim.simulate import simulate_sequence

    cfg = SimConfig(duration_s=20.0, seed=7,
                    cameras=replace(CameraRigConfig(), width=16, height=12, thermal_rate_hz=2.0))
    root = simulate_sequence(cfg, tmp_path / "seq", progress=False)
    seq = Sequence.open(root)
    stance = np.loadtxt(root / "truth" / "stance.csv", delimiter=",", dtype=np.int64, ndmin=2)
    truth = zv.mask_from_intervals(seq.foot_imu.stamps_ns, stance)
    zc = ZuptConfig().detector
    sa, sg = zv.resolve_sigmas(zc, SENSOR.accel_noise_density, SENSOR.gyro_noise_density, RATE)
    _, mask = zv.detect(seq.foot_imu.accel, seq.foot_imu.gyro, RATE, sa, sg, zc)
    p, r = zv.precision_recall(mask, truth)
    assert p > 0.99 and r > 0.95, (p, r)
    rec = run("zupt", root, tmp_path / "out", RunOptions())
    est = read_tum(tmp_path / "out" / "trajectory.tum")
    foot = evaluate_result(read_tum(root / "truth" / "foot_groundtruth.tum"), est, max_dt=0.03)
    path = foot.summary()["path_length_m"]
    assert rec["status"] == "ok" and path > 8.0
    assert np.linalg.norm(foot.gt_poses[-1, :2, 3] - foot.est_poses[-1, :2, 3]) < 0.01 * path
    body = evaluate_result(seq.groundtruth, est, max_dt=0.03)
    e_xy = np.linalg.norm(body.gt_poses[:, :2, 3] - body.est_poses[:, :2, 3], axis=1)
    assert 0.05 < np.sqrt(np.mean(e_xy**2)) < 0.35  # the foot-to-body offset, not INS drift


def test_a_long_foot_imu_hole_cuts_the_chain(tmp_path, foot_walk):
    """A 2 s hole (the last swing before the stop and the stop's start) is not integrated across: the
    track holds its position over the hole instead of jumping metres, and the cut is an event and a lost interval."""
    from hybrid_tio.core.trajectory import read_tum

    imu, poses, _, stop = foot_walk
    t = imu.stamps_ns * 1e-9
    keep = ~((t > stop[0] - 0.3) & (t < stop[0] + 1.7))
    gapped = ImuData(imu.stamps_ns[keep], imu.gyro[keep], imu.accel[keep])
    rec = run("zupt", write_foot_sequence(tmp_path / "seq", gapped, poses[keep]), tmp_path / "out",
              RunOptions(params={"output_rate_hz": 50.0}))
    cuts = [e for e in rec["events"] if e["type"] == "imu_gap_cut"]
    assert len(cuts) == 1 and cuts[0]["t_end_s"] - cuts[0]["t_s"] == pytest.approx(2.0, abs=0.01)
    assert rec["lost_intervals_s"] == [[cuts[0]["t_s"], cuts[0]["t_end_s"]]]
    assert [e["stream"] for e in rec["events"] if e["type"] == "imu_gap"] == ["imu", "foot_imu"]
    est = read_tum(tmp_path / "out" / "trajectory.tum")
    i0 = int(np.searchsorted(est.stamps_s, cuts[0]["t_s"], side="right")) - 1
    i1 = int(np.searchsorted(est.stamps_s, cuts[0]["t_end_s"]))
    jump = np.linalg.norm(est.poses[i1, :2, 3] - est.poses[i0, :2, 3])
    k0, k1 = np.searchsorted(gapped.stamps_ns * 1e-9, [est.stamps_s[i0], est.stamps_s[i1]])
    moved = np.linalg.norm(poses[keep][k1, :2, 3] - poses[keep][k0, :2, 3])
    assert moved < 1.0 and jump < moved + 0.1, (jump, moved)
