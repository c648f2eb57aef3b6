"""The foot IMU in the graph: heading and displacement maths with exact values, and the source end to end on a
short simulated walk."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from hybrid_tio.app.runner import RunOptions, run
from hybrid_tio.core.sensors import ImuSensor
from hybrid_tio.core.sequence import ImuData
from hybrid_tio.core.trajectory import read_tum
from hybrid_tio.eval.metrics import evaluate_result
from hybrid_tio.factors.graph.foot_config import FootFactorConfig
from hybrid_tio.factors.graph.foot_source import FootSource, displacement_covariance, heading, stance_positions
from hybrid_tio.sim.config import CameraRigConfig, SimConfig
from hybrid_tio.sim.simulate import simulate_sequence


def test_heading_is_the_rotation_from_foot_to_body_displacements():
    rng = np.random.default_rng(0)
    psi = 0.3
    R = np.array([[np.cos(psi), -np.sin(psi)], [np.sin(psi), np.cos(psi)]])
    foot = rng.normal(size=(5, 2))
    assert heading([(f, 1.7 * R @ f) for f in foot]) == pytest.approx(psi, abs=1e-14)


def test_displacement_covariance_is_rotated_by_the_heading_guess():
    cfg = FootFactorConfig(displacement_sigma_fraction=0.01, displacement_floor_m=0.01)
    cov = displacement_covariance(np.array([2.0, 0.0, 0.0]), np.array([1e-4, 4e-4, 0.0]), np.pi / 2, cfg)
    # per axis: growth + (1 % of 2 m)^2 + floor^2; the ZUPT frame's x and y swap under the 90 deg heading
    expected = np.diag([4e-4 + 4e-4 + 1e-4, 1e-4 + 4e-4 + 1e-4, 4e-4 + 1e-4])
    np.testing.assert_allclose(cov, expected, atol=1e-15)


def test_a_foot_imu_that_never_stands_still_adds_nothing_and_says_why():
    rng = np.random.default_rng(2)
    t = np.arange(400, dtype=np.int64) * 5_000_000
    imu = ImuData(t, rng.normal(0.0, 2.0, (400, 3)), rng.normal([0.0, 0.0, 9.8], 5.0, (400, 3)))
    sensor = ImuSensor(rate_hz=200.0, gyro_noise_density=1e-4, gyro_random_walk=1e-5, accel_noise_density=1e-3,
                       accel_random_walk=1e-4)
    source = FootSource(lambda: stance_positions(imu, sensor, "foot_imu/data.csv"), FootFactorConfig())
    events = source.add_to(SimpleNamespace(t_ns=int(t[-1])), None, None)
    assert source.fused == 0 and len(events) == 1 and "foot IMU not fused: foot_imu/data.csv" in events[0].message
    assert source.add_to(SimpleNamespace(t_ns=int(t[-1])), None, None) == []  # reported once


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    cfg = SimConfig(duration_s=12.0, seed=5, cameras=CameraRigConfig(width=32, height=24, write_rgb=False))
    return simulate_sequence(cfg, tmp_path_factory.mktemp("walk") / "seq", progress=False)


def test_foot_points_enter_the_graph_and_keep_it_at_least_as_accurate(walk, tmp_path):
    gt = read_tum(walk / "groundtruth.tum")
    ate, recs = {}, {}
    for sensors in ("imu,thermal", "imu,thermal,foot"):
        recs[sensors] = run("graph", walk, tmp_path / sensors,
                            RunOptions(oracle="0.005,0.05", seed=1, params={"sensors": sensors}))
        est = read_tum(tmp_path / sensors / "trajectory.tum")
        ate[sensors] = float(np.sqrt(np.mean(evaluate_result(gt, est).ate_errors_m ** 2)))
    rec = recs["imu,thermal,foot"]
    assert rec["status"] == "ok" and rec["sensors_used"] == ["imu", "thermal", "foot"]
    assert rec["foot_factors"] >= 5  # about one stance of the instrumented foot per second of walking
    assert ate["imu,thermal,foot"] < ate["imu,thermal"]
