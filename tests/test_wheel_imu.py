"""Wheel + gyro planar odometry: known-answer straight drive, accuracy on a simulated robot drive with
a biased gyro (bias made observable by the wheel yaw rate), body-frame output, bad input."""
import numpy as np
import pytest

from hybrid_tio.app.runner import RunOptions, run
from hybrid_tio.core.conventions import make_T
from hybrid_tio.core.errors import DataError
from hybrid_tio.core.sensors import CameraSensor, Radiometry, Sensors, WheelSensor
from hybrid_tio.core.sequence import Sequence, WheelData
from hybrid_tio.core.trajectory import Trajectory
from hybrid_tio.core.writer import SequenceWriter
from hybrid_tio.eval.metrics import evaluate
from hybrid_tio.factors import wheel_imu as wi
from hybrid_tio.factors.baseline_config import WheelImuConfig
from hybrid_tio.sim.inertial import ImuConfig, imu_from_trajectory, imu_sensor
from hybrid_tio.sim.motion import RobotConfig, generate_robot

RATE = 200.0
HEIGHT = 0.3
T_BODY_BASE = make_T(np.eye(3), np.array([0.0, 0.0, -HEIGHT]))
WHEEL = WheelSensor(rate_hz=50.0, T_body_sensor=T_BODY_BASE, speed_noise=0.01, yaw_rate_noise=0.02)


def test_straight_drive_known_answer():
    t = (np.arange(0, 5, 1 / RATE) * 1e9).astype(np.int64)
    wt = t[::4]
    wheel = WheelData(wt, np.full(len(wt), 0.5), np.zeros(len(wt)))
    res = wi.run_filter(t, np.full(len(t), 0.01), wheel, WHEEL, 1e-4, 1e-6, 0.01, WheelImuConfig(), t[::10])
    np.testing.assert_allclose(res["x"][-1, :3], [0.5 * (res["t_ns"][-1] - t[0]) * 1e-9, 0.0, 0.0], atol=1e-9)
    # a gyro bias not in the prior is learnt from the wheel yaw rate
    res = wi.run_filter(t, np.full(len(t), 0.03), wheel, WHEEL, 1e-4, 1e-6, 0.0, WheelImuConfig(), t[::10])
    assert res["x"][-1, 3] == pytest.approx(0.03, abs=3e-3)
    assert abs(res["x"][-1, 2]) < 0.01


def write_robot(root, with_wheel=True, seed=4):
    rng = np.random.default_rng(seed)
    route = np.array([[0, 0], [6, 0], [6, 4], [0, 4], [0, 1]], float)
    mot = generate_robot(route, 40.0, RobotConfig(height_m=HEIGHT, pause_probability=0.0), rng)
    t = np.arange(mot.body.t_start, mot.body.t_end, 1 / RATE)
    icfg = ImuConfig()
    s = imu_from_trajectory(mot.body, t, icfg, rng)
    kin = mot.ground.kinematics(t[::4])
    yaw_rate = kin.omega_b[:, 2]
    speed = np.einsum("ni,ni->n", kin.v, kin.R[:, :, 0])
    sensors = Sensors(thermal=CameraSensor(rate_hz=2.0, width=8, height=6, intrinsics=[8.0, 8.0, 4.0, 3.0],
                                           radiometry=Radiometry()),
                      imu=imu_sensor(icfg, RATE), wheel=WHEEL if with_wheel else None)
    w = SequenceWriter(root, name="robot", platform="robot", sensors=sensors)
    t_ns = (t * 1e9).astype(np.int64)
    for tf in t_ns[::100]:
        w.add_frame("thermal", int(tf), np.full((6, 8), 20000, np.uint16))
    w.write_imu("imu", t_ns, s.gyro, s.accel)
    if with_wheel:
        w.write_wheel(t_ns[::4], speed * 1.002 + rng.normal(0, 0.01, len(speed)),
                      yaw_rate + rng.normal(0, 0.02, len(speed)))
    w.write_groundtruth(Trajectory(t[::10], mot.body.poses(t[::10])))
    return w.close(tags=["test"]), mot.route_length_m


def test_robot_drive_accuracy_and_frames(tmp_path):
    root, _ = write_robot(tmp_path / "seq")
    rec = run("wheel", root, tmp_path / "out", RunOptions())
    assert rec["status"] == "ok"
    seq = Sequence.open(root)
    from hybrid_tio.core.trajectory import read_tum

    est = read_tum(tmp_path / "out" / "trajectory.tum")
    m = evaluate(seq.groundtruth, est, max_dt=0.011)
    assert m["path_length_m"] > 10
    assert m["ate_rmse_m"] < 0.01 * m["path_length_m"], m
    np.testing.assert_allclose(est.positions[:, 2], HEIGHT, atol=1e-12)  # the body rides 0.3 m above the base


def test_missing_wheel_is_a_clear_error(tmp_path):
    root, _ = write_robot(tmp_path / "seq", with_wheel=False)
    with pytest.raises(DataError, match=r"wheel.*needs wheel odometry"):
        wi.estimate_wheel(Sequence.open(root), RunOptions())
