"""Wheel-odometry rotation windows (known answers) and the robot's camera clock from them, through every mode."""
import dataclasses

import numpy as np
import pytest

from hybrid_tio.core.conventions import R_from_euler, make_T, so3_log
from hybrid_tio.core.estimator import RunOptions
from hybrid_tio.core.events import EventType
from hybrid_tio.core.sensors import WheelSensor
from hybrid_tio.core.sequence import Sequence, WheelData
from hybrid_tio.factors.clock import camera_clock_offset
from hybrid_tio.factors.graph_config import TimeOffsetConfig
from hybrid_tio.factors.wheel_rotation import wheel_rotations

OFFSET_S = 1.2


def test_constant_yaw_rate_gives_exact_windows_in_the_body_frame():
    """0.5 rad/s for 0.1 s windows of 50 Hz samples: 0.05 rad about the base z axis, which a base rolled by
    90 deg about x sees as the body's -y axis."""
    t = 1_000_000_000 + np.arange(101) * 20_000_000
    wheel = WheelData(t, np.ones(101), np.full(101, 0.5))
    base = WheelSensor(rate_hz=50.0, T_body_sensor=make_T(R_from_euler(np.array([np.pi / 2, 0.0, 0.0])), [0, 0, -0.3]))
    rots = wheel_rotations(wheel, base, window_s=0.1, sigma_rad=2e-3)
    assert len(rots) == 20 and (rots[0].t0_ns, rots[0].t1_ns) == (t[0], t[5])
    assert all(m.t1_ns - m.t0_ns == 100_000_000 for m in rots)
    for m in rots:
        np.testing.assert_allclose(so3_log(m.T[:3, :3]), [0.0, -0.05, 0.0], atol=1e-12)
        np.testing.assert_allclose(m.T[:3, 3], 0.0)
        np.testing.assert_allclose(np.diag(m.cov)[:3], 4e-6)


def test_a_window_over_a_gap_is_skipped_and_bad_settings_are_refused():
    t = np.concatenate([np.arange(6), np.arange(20, 26)]) * 20_000_000
    wheel = WheelData(t, np.ones(12), np.ones(12))
    rots = wheel_rotations(wheel, WheelSensor(rate_hz=50.0), window_s=0.1, sigma_rad=1e-3)
    assert [(m.t0_ns, m.t1_ns) for m in rots] == [(0, 100_000_000), (400_000_000, 500_000_000)]
    for bad in ({"window_s": 0.0, "sigma_rad": 1e-3}, {"window_s": 0.1, "sigma_rad": -1.0}):
        with pytest.raises(ValueError, match="must be > 0"):
            wheel_rotations(wheel, WheelSensor(rate_hz=50.0), **bad)


@pytest.fixture(scope="module")
def misaligned_robot(tmp_path_factory):
    from hybrid_tio.sim.config import SimConfig
    from hybrid_tio.sim.simulate import simulate_sequence

    cfg = SimConfig(platform="robot", scenario="lab", duration_s=16.0, time_offset_imu_s=OFFSET_S, seed=9601)
    return simulate_sequence(cfg, tmp_path_factory.mktemp("robot") / "robot", progress=False)


@pytest.mark.slow
def test_a_robot_offset_comes_from_its_wheels_and_every_mode_applies_it(misaligned_robot):
    from hybrid_tio.factors.graph_mode import estimate_graph
    from hybrid_tio.factors.strapdown import estimate_imu
    from hybrid_tio.factors.wheel_imu import estimate_wheel

    seq = Sequence.open(misaligned_robot)
    est, source = camera_clock_offset(seq, TimeOffsetConfig())
    assert source == "wheel" and est.observable and est.offset_s == pytest.approx(OFFSET_S, abs=0.01)
    for estimate, opts in ((estimate_wheel, RunOptions()), (estimate_imu, RunOptions()),
                           (estimate_graph, RunOptions(oracle="0.002,0.005"))):
        res = estimate(Sequence.open(misaligned_robot), opts)
        (ev,) = [e for e in res.events if e.type is EventType.TIME_OFFSET]
        assert ev.details["source"] == "wheel" and ev.details["offset_s"] == est.offset_s
        assert res.info["time_offset_s"] == est.offset_s


def test_a_robot_without_wheels_reports_its_offset_unobservable(misaligned_robot):
    seq = Sequence.open(misaligned_robot)
    seq.wheel = None
    est, source = camera_clock_offset(seq, TimeOffsetConfig())
    assert source is None and not est.observable and est.offset_s == 0.0 and est.used == 0


def test_a_weak_wheel_estimate_is_kept_only_when_the_images_agree(misaligned_robot):
    """On this 16 s robot the wheel windows give 1.198 s and the thermal images 1.134 s."""
    seq = Sequence.open(misaligned_robot)
    strict = TimeOffsetConfig(wheel_min_separation_per_window=1e9)  # the wheel thresholds alone now refuse it
    loose = dataclasses.replace(strict, wheel_agreement_s=0.1)
    est, source = camera_clock_offset(seq, loose)
    assert source == "wheel+images" and est.observable and est.offset_s == pytest.approx(OFFSET_S, abs=0.01)
    for cfg in (strict,  # 0.035 s: the two are 0.064 s apart
                dataclasses.replace(loose, wheel_agreement_s=0.0),  # the check off
                dataclasses.replace(loose, wheel_agreement_min_separation_per_window=1e9)):  # too little evidence
        refused, source = camera_clock_offset(seq, cfg)
        assert source == "wheel" and not refused.observable and refused.offset_s == 0.0
    seq.thermal.stamps_ns = seq.thermal.stamps_ns + 300_000_000  # images 0.3 s off the wheels
    assert camera_clock_offset(seq, loose)[1] == "wheel"
