"""IMU-only strapdown: exact static behaviour, known-answer integration of an analytic motion, static
initialisation (roll, pitch, gyro bias), bad-input reporting, and the runner end to end."""
import json

import numpy as np
import pytest

from hybrid_tio.app.runner import RunOptions, run
from hybrid_tio.core.conventions import GRAVITY_W, R_from_euler, euler_from_R, make_T, so3_exp
from hybrid_tio.core.errors import DataError
from hybrid_tio.core.sensors import CameraSensor, ImuSensor, Radiometry, Sensors
from hybrid_tio.core.sequence import ImuData, Sequence
from hybrid_tio.core.trajectory import Trajectory
from hybrid_tio.core.writer import SequenceWriter
from hybrid_tio.factors import strapdown as sd
from hybrid_tio.factors.baseline_config import StaticInitConfig

RATE = 400.0
SENSOR = ImuSensor(rate_hz=RATE, gyro_noise_density=1e-4, gyro_random_walk=1e-6, accel_noise_density=1e-3,
                   accel_random_walk=1e-5)
TILT = np.array([0.1, -0.05, 0.0])
W_Z = 0.3  # rad/s, yaw rate while moving


def analytic_motion(t: np.ndarray, t_move: float):
    """Still until ``t_move`` (tilted IMU), then yaw at W_Z with p = [0.1 s^2, 0.5 (sin s - s), 0]
    (s = t - t_move). Returns exact R, p, body gyro, body specific force."""
    s = np.clip(t - t_move, 0.0, None)
    moving = t > t_move
    R0 = R_from_euler(TILT)
    R = np.array([so3_exp(np.array([0, 0, W_Z * si])) @ R0 for si in s])
    p = np.column_stack([0.1 * s**2, 0.5 * (np.sin(s) - s), np.zeros_like(s)])  # starts at rest
    a = np.column_stack([np.where(moving, 0.2, 0.0), -0.5 * np.sin(s), np.zeros_like(s)])
    gyro = np.where(moving[:, None], R0.T @ np.array([0, 0, W_Z]), 0.0)
    accel = np.einsum("nji,nj->ni", R, a - GRAVITY_W)
    return R, p, gyro, accel


def make_imu(duration=6.0, t_move=1.0, bias_g=(0.0, 0.0, 0.0)):
    t = np.arange(0, duration, 1 / RATE)
    R, p, gyro, accel = analytic_motion(t, t_move)
    return t, R, p, ImuData((t * 1e9).astype(np.int64) + 10**9, gyro + bias_g, accel)


def test_mechanise_static_is_exact():
    R, v, p = R_from_euler(TILT), np.zeros(3), np.zeros(3)
    f = R.T @ (-GRAVITY_W)
    for _ in range(1000):
        R, v, p, _ = sd.mechanise_step(R, v, p, np.zeros(3), f, 0.005)
    np.testing.assert_allclose(p, 0, atol=1e-10)
    np.testing.assert_allclose(v, 0, atol=1e-10)


def test_static_init_recovers_roll_pitch_and_gyro_bias():
    bias = np.array([0.004, -0.003, 0.002])
    _, _, _, imu = make_imu(bias_g=bias)
    init = sd.static_init(imu, SENSOR, StaticInitConfig(window_s=0.5), "imu.csv")
    np.testing.assert_allclose(euler_from_R(init.R)[:2], TILT[:2], atol=1e-9)
    np.testing.assert_allclose(init.gyro_bias, bias, atol=1e-12)
    assert imu.stamps_ns[init.index] <= imu.stamps_ns[0] + 1.0e9  # still window ends by the motion start


def test_static_init_without_still_window_raises():
    t = np.arange(0, 2, 1 / RATE)
    rng = np.random.default_rng(0)
    accel = rng.normal(0, 5.0, (len(t), 3)) + [0, 0, 9.8]
    imu = ImuData((t * 1e9).astype(np.int64), rng.normal(0, 1.0, (len(t), 3)), accel)
    with pytest.raises(DataError, match=r"imu\.csv.*no still window"):
        sd.static_init(imu, SENSOR, StaticInitConfig(), "imu.csv")


def test_integrate_known_answer():
    _, R, p, imu = make_imu(bias_g=np.array([0.0, 0.0, 0.002]))
    init = sd.static_init(imu, SENSOR, StaticInitConfig(window_s=0.5), "imu.csv")
    out = sd.output_stamps(int(imu.stamps_ns[init.index]), int(imu.stamps_ns[-1]), 50.0)
    ts, Rs, ps = sd.integrate(imu, init, out)
    k = np.searchsorted(imu.stamps_ns, ts)
    p_ref = p[k] - p[init.index]
    # exact inputs: only discretisation error remains (first-order hold at 400 Hz, 5 s)
    assert np.max(np.linalg.norm(ps - p_ref, axis=1)) < 5e-3
    yaw_err = euler_from_R(Rs[-1] @ R[k[-1]].T)[2]
    assert abs(yaw_err) < 1e-3
    assert np.all(np.diff(ts) > 0) and abs((ts[1] - ts[0]) * 1e-9 - 0.02) < 1.5 / RATE


def write_seq(root, imu: ImuData, t_gt, R_gt, p_gt, nan_row: bool = False):
    sensors = Sensors(thermal=CameraSensor(rate_hz=5.0, width=8, height=6, intrinsics=[8.0, 8.0, 4.0, 3.0],
                                           radiometry=Radiometry()), imu=SENSOR)
    w = SequenceWriter(root, name="analytic", platform="handheld", sensors=sensors)
    for tf in imu.stamps_ns[:: int(RATE / 5)]:
        w.add_frame("thermal", int(tf), np.full((6, 8), 20000, np.uint16))
    accel = imu.accel.copy()
    if nan_row:
        accel[700] = np.nan
    w.write_imu("imu", imu.stamps_ns, imu.gyro, accel)
    w.write_groundtruth(Trajectory(t_gt, np.stack([make_T(r, q) for r, q in zip(R_gt, p_gt)])))
    return w.close(tags=["test"])


def test_runner_end_to_end_with_nan_row(tmp_path):
    t, R, p, imu = make_imu()
    root = write_seq(tmp_path / "seq", imu, t[::8] + 1.0, R[::8], p[::8], nan_row=True)
    rec = run("imu", root, tmp_path / "out", RunOptions(params={"output_rate_hz": 20.0}))
    assert rec["status"] == "ok"
    dropped = [e for e in rec["events"] if e["type"] == "imu_samples_dropped"]
    assert [(e["stream"], e["samples"], e["reason"]) for e in dropped] == [("imu", 1, "non-finite value")]
    stored = json.loads((tmp_path / "out" / "run.json").read_text())
    assert stored["status"] == "ok"
    traj = Sequence.open(root)  # the stream is still readable
    assert len(traj.imu) == len(imu) - 1
    est = (tmp_path / "out" / "trajectory.tum").read_text().splitlines()
    assert 90 < len(est) < 110  # 5 s at 20 Hz


def test_saturation_is_reported(tmp_path):
    t, R, p, imu = make_imu()
    imu.gyro[1000:1004, 2] = SENSOR.saturation_gyro
    root = write_seq(tmp_path / "seq", imu, t[::8] + 1.0, R[::8], p[::8])
    seq = Sequence.open(root)
    ev = sd.saturation_events(seq.imu, seq.sensors.imu, "imu")
    sat = [e for e in ev if e.type == "imu_saturated"]
    assert len(sat) == 1 and sat[0].details == {"stream": "imu", "samples": 4}


def test_gyro_rotation_known_answer():
    t = (np.arange(0, 1.0, 1 / RATE) * 1e9).astype(np.int64)
    w = np.array([0.2, -0.1, 0.4])
    bias = np.array([0.01, 0.0, -0.02])
    imu = ImuData(t, np.tile(w + bias, (len(t), 1)), np.zeros((len(t), 3)))
    t0, t1 = int(t[10] + 1_000_000), int(t[300] - 2_000_000)  # ends between samples
    R = sd.gyro_rotation(imu, t0, t1, bias)
    np.testing.assert_allclose(R, so3_exp(w * (t1 - t0) * 1e-9), atol=1e-12)


def test_config_overrides_typed_and_checked():
    from hybrid_tio.core.config_tree import with_overrides
    from hybrid_tio.core.errors import ConfigError
    from hybrid_tio.factors.baseline_config import ZuptConfig

    cfg = with_overrides(ZuptConfig(), {"ekf.zupt_sigma": "0.02", "detector.shoe.window": 7,
                                        "detector.sigma_gyro": "null"})
    assert cfg.ekf.zupt_sigma == 0.02 and cfg.detector.shoe.window == 7 and cfg.detector.sigma_gyro is None
    assert ZuptConfig().ekf.zupt_sigma == 0.01  # defaults untouched
    with pytest.raises(ConfigError, match=r"ekf\.bogus"):
        with_overrides(ZuptConfig(), {"ekf.bogus": 1})
    with pytest.raises(ConfigError, match="window"):
        with_overrides(ZuptConfig(), {"detector.shoe.window": "abc"})
