"""Shared fixtures: a tiny valid sequence written with the project's own writer."""
from __future__ import annotations

import numpy as np
import pytest

from hybrid_tio.core.conventions import make_T
from hybrid_tio.core.sensors import CameraSensor, ImuSensor, Radiometry, Sensors
from hybrid_tio.core.trajectory import Trajectory
from hybrid_tio.core.writer import SequenceWriter


def write_tiny_sequence(root, *, n_frames: int = 6, rate_hz: float = 10.0, width: int = 16, height: int = 12, seed: int = 0):
    """A static, well-formed sequence: thermal + IMU at rest + ground truth. Returns the folder."""
    rng = np.random.default_rng(seed)
    sensors = Sensors(
        thermal=CameraSensor(rate_hz=rate_hz, width=width, height=height, intrinsics=[10.0, 10.0, width / 2, height / 2], radiometry=Radiometry()),
        imu=ImuSensor(rate_hz=100.0, gyro_noise_density=1e-4, gyro_random_walk=1e-5, accel_noise_density=1e-3, accel_random_walk=1e-4),
    )
    w = SequenceWriter(root, name="tiny", platform="handheld", sensors=sensors)
    t_ns = (np.arange(n_frames) * (1e9 / rate_hz)).astype(np.int64) + 1_000_000_000
    for t in t_ns:
        w.add_frame("thermal", int(t), (16384 + rng.integers(0, 50, size=(height, width))).astype(np.uint16))
    imu_t = np.arange(int(t_ns[0]) - 100_000_000, int(t_ns[-1]) + 100_000_000, 10_000_000, dtype=np.int64)
    w.write_imu("imu", imu_t, np.zeros((len(imu_t), 3)), np.tile([0.0, 0.0, 9.80665], (len(imu_t), 1)))
    w.write_groundtruth(Trajectory(t_ns / 1e9, np.repeat(make_T(np.eye(3), np.zeros(3))[None], n_frames, axis=0)))
    return w.close(tags=["test"])


@pytest.fixture
def tiny_sequence(tmp_path):
    return write_tiny_sequence(tmp_path / "seq")
