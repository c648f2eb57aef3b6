"""Wheel odometry in the graph (robot): one preintegrated ``BetweenFactorPose3`` per keyframe interval.

The base's planar motion between consecutive keyframes (``factors.wheel_preintegration``, camera clock = wheel
clock) is mapped to the body through ``T_body_base = sensors.wheel.T_body_sensor`` (conjugation; covariance by the
adjoint, GTSAM order). Roll, pitch and height are loose, or tight under the planar-motion prior
(``WheelFactorConfig.planar_prior``). Implements :class:`~hybrid_tio.factors.graph.step.FactorSource`.
"""
from __future__ import annotations

import gtsam
import numpy as np

from hybrid_tio.core.conventions import conjugate_covariance, conjugate_relative_pose
from hybrid_tio.core.events import RunEvent
from hybrid_tio.core.sensors import WheelSensor
from hybrid_tio.core.sequence import WheelData
from hybrid_tio.factors.graph.sensor_config import WheelFactorConfig
from hybrid_tio.factors.graph.step import KeyframeStep
from hybrid_tio.factors.noise_models import gaussian_noise
from hybrid_tio.factors.smoother import X
from hybrid_tio.factors.wheel_preintegration import WheelDelta, WheelNoise, preintegrate


def wheel_noise(sensor: WheelSensor, cfg: WheelFactorConfig) -> WheelNoise:
    """The preintegration noise from the sensor's white noise (per sample, at its rate) and the slip model."""
    root_rate = np.sqrt(sensor.rate_hz)
    return WheelNoise(speed_density=sensor.speed_noise * cfg.speed_noise_scale / root_rate,
                      yaw_rate_density=sensor.yaw_rate_noise * cfg.yaw_rate_noise_scale / root_rate,
                      slip_speed_fraction=cfg.slip_speed_fraction, slip_yaw_rate_fraction=cfg.slip_yaw_rate_fraction,
                      slip_yaw_rate_per_speed=cfg.slip_yaw_rate_per_speed, position_floor_m=cfg.position_floor_m)


def body_relative_pose(delta: WheelDelta, T_body_base: np.ndarray,
                       cfg: WheelFactorConfig) -> tuple[np.ndarray, np.ndarray]:
    """``T_body0_body1`` and its 6x6 covariance (GTSAM order) from the base's preintegrated motion."""
    if cfg.planar_prior:
        cov_base = delta.pose_covariance(cfg.planar_rot_sigma_rad, cfg.planar_z_sigma_m)
    else:
        cov_base = delta.pose_covariance(cfg.loose_rot_sigma_rad, cfg.loose_z_sigma_m)
    return conjugate_relative_pose(delta.pose(), T_body_base), conjugate_covariance(cov_base, T_body_base)


def make_wheel_factor(key_i: int, key_j: int, T_rel: np.ndarray, cov: np.ndarray,
                      cfg: WheelFactorConfig) -> gtsam.BetweenFactorPose3:
    """``BetweenFactorPose3(X_i, X_j, T_rel)`` with the full covariance (Huber-robust when ``cfg.huber_k``)."""
    return gtsam.BetweenFactorPose3(key_i, key_j, gtsam.Pose3(T_rel), gaussian_noise(0.5 * (cov + cov.T), cfg.huber_k))


class WheelSource:
    """Preintegrated wheel odometry between each pair of consecutive keyframes the wheel samples span.

    ``fused`` counts the factors added, ``uncovered`` the intervals the wheel stream does not span."""

    def __init__(self, wheel: WheelData, sensor: WheelSensor, cfg: WheelFactorConfig):
        self.wheel, self.T_body_base, self.cfg = wheel, sensor.T_body_sensor, cfg
        self.noise = wheel_noise(sensor, cfg)
        self.fused = 0
        """Wheel factors added to the graph."""
        self.uncovered = 0
        """Keyframe intervals outside the wheel stream (no factor)."""

    def add_to(self, step: KeyframeStep, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> list[RunEvent]:
        """Add the wheel factor from key ``step.k_prev`` to ``step.k`` when the wheel samples span the interval."""
        t = self.wheel.stamps_ns
        t0, t1 = int(step.prev.t_ns), int(step.t_ns)
        if len(t) < 2 or t[0] > t0 or t[-1] < t1:
            self.uncovered += 1
            return []
        delta = preintegrate(t, self.wheel.v, self.wheel.omega, t0, t1, self.noise)
        T_rel, cov = body_relative_pose(delta, self.T_body_base, self.cfg)
        graph.add(make_wheel_factor(X(step.k_prev), X(step.k), T_rel, cov, self.cfg))
        self.fused += 1
        return []
