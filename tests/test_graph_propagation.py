"""IMU propagation across keyframe intervals (factors/graph/propagation.py): short gaps bridged and long
gaps cut, each reported once; keyframes inside a cut gap skipped; a constant-velocity coast after it."""
from __future__ import annotations

import gtsam
import numpy as np
import pytest

from hybrid_tio.core.conventions import GRAVITY, make_T
from hybrid_tio.core.events import EventType
from hybrid_tio.core.sequence import ImuData
from hybrid_tio.factors.graph.propagation import ImuPropagator
from hybrid_tio.factors.graph_config import GraphConfig
from hybrid_tio.factors.smoother import KeyState
from hybrid_tio.sim.inertial import ImuConfig, imu_sensor

RATE = 100.0
MS = 1_000_000  # ns per ms
T0 = 10_000 * MS


def level_imu(drop: slice) -> ImuData:
    """A level IMU at rest for 3 s at 100 Hz (stamps from 10 s) with samples ``drop`` removed."""
    t = T0 + np.arange(300, dtype=np.int64) * 10 * MS
    keep = np.ones(len(t), bool)
    keep[drop] = False
    accel = np.tile([0.0, 0.0, GRAVITY], (keep.sum(), 1))
    return ImuData(t[keep], np.zeros((keep.sum(), 3)), accel)


def state(t_ns: int, vel=(0.0, 0.0, 0.0)) -> KeyState:
    pose = make_T(np.eye(3), np.array([1.0, 2.0, 3.0]))
    return KeyState(t_ns, pose, np.array(vel, float), gtsam.imuBias.ConstantBias())


SENSOR = imu_sensor(ImuConfig(), RATE)


def test_short_gap_is_bridged_and_reported_once():
    prop = ImuPropagator(level_imu(slice(100, 110)), SENSOR, GraphConfig())  # samples 1.00-1.09 s missing: 0.11 s hole
    step = prop.step(state(T0 + 500 * MS), T0 + 1500 * MS)
    assert not step.skipped and not step.cut and step.pim is not None and step.saturated == 0
    assert [e.type for e in step.events] == [EventType.IMU_GAP_BRIDGED]
    assert (step.events[0].t_s, step.events[0].t_end_s) == pytest.approx((10.99, 11.10), abs=1e-12)
    assert step.pim.deltaTij() == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(step.guess.pose, state(0).pose, atol=1e-9)  # at rest, zero bias: stays put
    np.testing.assert_allclose(step.guess.vel, 0.0, atol=1e-9)
    again = prop.step(state(T0 + 900 * MS), T0 + 1200 * MS)  # the same gap in another interval
    assert again.events == [] and again.pim is not None


def test_long_gap_skips_the_keyframes_inside_and_coasts_after_it():
    prop = ImuPropagator(level_imu(slice(100, 170)), SENSOR, GraphConfig())  # 0.71 s hole > max_gap_s 0.5
    prev = state(T0 + 500 * MS, vel=(0.5, 0.0, 0.0))
    inside = prop.step(prev, T0 + 1200 * MS)
    assert inside.skipped and inside.pim is None
    assert [e.type for e in inside.events] == [EventType.IMU_GAP_CUT]
    cut = inside.events[0]
    assert (cut.t_s, cut.t_end_s) == pytest.approx((10.99, 11.70), abs=1e-12) and "0.710 s" in cut.message
    assert prop.step(prev, T0 + 1500 * MS).events == []  # still inside: skipped, not reported again
    after = prop.step(prev, T0 + 2000 * MS)
    assert after.cut and not after.skipped and after.events == []
    assert after.coast_s == pytest.approx(1.5)
    np.testing.assert_allclose(after.guess.pose[:3, 3], [1.0 + 0.5 * 1.5, 2.0, 3.0])
    np.testing.assert_allclose(after.guess.pose[:3, :3], np.eye(3))
    assert after.guess.t_ns == T0 + 2000 * MS and after.guess.vel is not prev.vel


def test_clipped_samples_are_counted_and_reported():
    imu = level_imu(slice(0, 0))
    imu.gyro[120:123, 2] = SENSOR.saturation_gyro
    step = ImuPropagator(imu, SENSOR, GraphConfig()).step(state(T0 + 1000 * MS), T0 + 1500 * MS)
    assert step.saturated == 3
    sat = [e for e in step.events if e.type is EventType.IMU_SATURATED]
    assert len(sat) == 1 and sat[0].details == {"samples": 3}
    assert (sat[0].t_s, sat[0].t_end_s) == pytest.approx((11.0, 11.5))
