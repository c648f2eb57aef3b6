"""Declared sensors of the graph: selection and its errors, and wheel odometry fused end to end."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from hybrid_tio.app.runner import run
from hybrid_tio.core.errors import ConfigError, DataError
from hybrid_tio.core.estimator import RunOptions
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import read_tum
from hybrid_tio.eval.metrics import evaluate_result
from hybrid_tio.factors.graph.sensor_selection import available_sensors, sensors_to_use
from tests.support.sequences import write_moving_sequence

SPEED, YAW_RATE = 0.5, 0.4


def _robot_sequence(root: Path) -> Path:
    """The moving test sequence (a circle at SPEED, YAW_RATE) as a robot with exact wheel odometry (base = body)."""
    write_moving_sequence(root, seconds=3.0, speed=SPEED, yaw_rate=YAW_RATE)
    t = np.arange(500_000_000, 4_500_000_000, 20_000_000, dtype=np.int64)
    rows = "".join(f"{ti},{SPEED},{YAW_RATE}\n" for ti in t)
    (root / "wheel").mkdir()
    (root / "wheel" / "data.csv").write_text("#timestamp [ns],v [m s^-1],omega [rad s^-1]\n" + rows)
    meta = yaml.safe_load((root / "sequence.yaml").read_text())
    meta["platform"] = "robot"
    meta["sensors"]["wheel"] = {"rate_hz": 50.0, "T_body_sensor": np.eye(4).tolist(), "speed_noise": 0.01,
                                "yaw_rate_noise": 0.01}
    (root / "sequence.yaml").write_text(yaml.safe_dump(meta))
    return root


@pytest.fixture(scope="module")
def robot_seq(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _robot_sequence(tmp_path_factory.mktemp("robot") / "seq")


def test_default_is_every_fusable_sensor_and_declared_ones_are_checked(robot_seq: Path):
    seq = Sequence.open(robot_seq)
    assert available_sensors(seq) == ("imu", "thermal", "wheel", "rgb")
    assert sensors_to_use(seq, None) == ("imu", "thermal", "wheel")  # RGB is opt-in on a robot
    assert sensors_to_use(seq, "imu,thermal,wheel,rgb") == ("imu", "thermal", "wheel", "rgb")
    assert sensors_to_use(seq, "wheel, imu") == ("imu", "wheel")
    assert sensors_to_use(seq, "rgb,imu") == ("imu", "rgb")
    with pytest.raises(DataError, match=r"sequence\.yaml.*'foot' was declared"):
        sensors_to_use(seq, "imu,foot")
    with pytest.raises(ConfigError, match="needs the body IMU"):
        sensors_to_use(seq, "thermal,wheel")
    with pytest.raises(ConfigError, match="unknown"):
        sensors_to_use(seq, "imu,lidar")
    with pytest.raises(ConfigError, match="twice"):
        sensors_to_use(seq, "imu,imu")


def test_rgb_is_a_default_on_foot(tmp_path: Path):
    root = write_moving_sequence(tmp_path / "walk", seconds=3.0, speed=SPEED, yaw_rate=YAW_RATE)
    seq = Sequence.open(root)
    assert seq.platform == "handheld" and available_sensors(seq) == ("imu", "thermal", "rgb")
    assert sensors_to_use(seq, None) == ("imu", "thermal", "rgb")  # no foot IMU here; the RGB directions are on


def test_wheel_factors_carry_the_speed_the_imu_alone_cannot(robot_seq: Path, tmp_path: Path):
    """The start moves at 0.5 m/s and the velocity prior says 0 +- 0.1: the IMU alone dead-reckons the wrong
    speed, the wheels give the right one."""
    gt = read_tum(robot_seq / "groundtruth.tum")
    ate = {}
    for sensors in ("imu", "imu,wheel"):
        rec = run("graph", robot_seq, tmp_path / sensors, RunOptions(params={"sensors": sensors}))
        assert rec["sensors_used"] == sensors.split(",")
        est = read_tum(tmp_path / sensors / "trajectory.tum")
        ate[sensors] = float(np.sqrt(np.mean(evaluate_result(gt, est).ate_errors_m ** 2)))
        if sensors == "imu,wheel":
            assert rec["status"] == "ok"
            assert rec["wheel_factors"] == rec["keyframes"] - 1
        else:
            assert rec["status"] == "failed" and "wheel_factors" not in rec
    assert ate["imu,wheel"] < 0.02
    assert ate["imu"] > 10 * ate["imu,wheel"]
