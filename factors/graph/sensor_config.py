"""Config of the graph's optional sensors: the sensor selection, wheel odometry (robot) and the foot IMU (hand-held).

Nodes of :class:`~hybrid_tio.factors.graph_config.GraphConfig` (``wheel``, ``foot``); override with dotted keys,
e.g. ``{"wheel.slip_speed_fraction": 0.1}``.
"""
from __future__ import annotations

from dataclasses import dataclass

from hybrid_tio.core.config_tree import positive, require

GRAPH_SENSORS = ("imu", "thermal", "wheel", "foot", "rgb")
"""Sensors the graph can fuse: the body IMU (always needed), the thermal camera (learned, oracle or file
relative poses), wheel odometry (robot), the foot IMU (hand-held) and the RGB camera's tracks while it tracks, as
translation directions between camera keyframes or smart projection factors (``camera_source``, by
``camera.factors``; ``camera.camera: thermal`` takes the thermal tracks)."""
DEFAULT_SENSORS: dict[str, tuple[str, ...]] = {"handheld": ("imu", "thermal", "foot", "rgb"),
                                               "robot": ("imu", "thermal", "wheel")}
"""Sensors fused per ``sequence.yaml`` platform when none are declared (those of these the sequence has): the RGB
directions are on by default on foot and opt-in on wheels (``--sensors imu,thermal,wheel,rgb``). The rule a default
needs: a 10 % gain in the geometric mean of the graph ATE ratios with / without, and no walk 10 % worse, on the
paper-plus training and validation walks (``hybrid-tio run --mode graph --sensors ...``, the shipped model, the
direction defaults of this revision: the Sampson minimum, ``huber_k`` 0.5). Hand-held, without / with (m):
validation hh_library_5 0.235 / 0.248, hh_corridor_4 0.126 / 0.092; training hh_office_1 0.382 / 0.290,
hh_corridor_3 0.080 / 0.085, hh_apartment_1 0.081 / 0.064, hh_storage_1 0.217 / 0.120 and the misaligned
hh_library_4 0.374 / 0.278, hh_office_2 0.148 / 0.093, hh_library_extra_1 0.318 / 0.270: geometric mean 0.78, worst
+6 %; the training smoke walk hh_firefighter_extra_2 0.286 / 0.286 (one direction passes the health checks there).
Robot: rb_lab_train_1 0.015 / 0.015, rb_corridor_train_1 0.037 / 0.037, rb_office_train_2 (poor light) 0.048 /
0.050, validation rb_lab_train_9 (dark) 0.014 / 0.018, rb_corridor_train_8 0.052 / 0.052, rb_office_train_6 (poor)
0.011 / 0.010: no gain, and 26 % worse in the dark, where the wheels already hold the path to centimetres. Single-walk
ratios are noisy: on hh_corridor_3, directions replaced by the truth plus an independent error of each measured
error's size gave 0.065 and 0.135 m for two seeds. On ten new walks (seeds 9301-9304, 9311-9314; not used to
choose) the eight hand-held ratios had a geometric mean of 0.97, from 0.74 (a 30 s library walk with a 1.4 s IMU
offset, 0.102 -> 0.076 m, and a 160 s office walk, 0.342 -> 0.252 m) to 1.48 (a 40 s corridor, 0.129 -> 0.190 m):
the gain measured on train and validation did not carry over."""


@dataclass
class WheelFactorConfig:
    """Wheel odometry preintegrated between consecutive keyframes (``factors.wheel_preintegration``) as a
    ``BetweenFactorPose3`` on the body poses, through ``sensors.wheel.T_body_sensor``. Slip defaults from the
    per-interval errors on the suite's robot train sequences (``benchmarks/wheel_noise.py``)."""

    speed_noise_scale: float = 1.0
    """Multiplier on ``sensors.wheel.speed_noise`` (white, per sample; density = sigma / sqrt(rate))."""
    yaw_rate_noise_scale: float = 1.0
    """Multiplier on ``sensors.wheel.yaw_rate_noise`` (white, per sample)."""
    slip_speed_fraction: float = 0.1
    """Sigma of the speed error held over a keyframe interval, fraction of the mean |v| (slip, wheel radius). A slip
    lasts 0.3-1.5 s, many keyframe intervals, so the per-interval fit (0.05) made the fused position
    over-confident; 0.1 is the smallest of 0.05 / 0.1 / 0.15 / 0.25 with every validation robot's fused pose
    ANEES/6 at most 2 (``benchmarks/graph_consistency.py --sequences`` on data/suite_v2's validation robots, oracle
    0.005,0.02: rb_corridor_train_8 2.37 / 1.49 / 1.14 / 0.99; ATE 0.050 / 0.052 / 0.051 / 0.056 m; rb_lab_train_9
    ATE 0.014 / 0.018 / 0.023 / 0.033 m)."""
    slip_yaw_rate_fraction: float = 0.03
    """Sigma of the yaw-rate error held over an interval, fraction of the mean |yaw rate| (track width)."""
    slip_yaw_rate_per_speed: float = 0.03
    """Sigma of the yaw-rate error held over an interval per unit mean |v|, rad s^-1 per m s^-1 (slip)."""
    position_floor_m: float = 2e-4
    """Sigma added to each horizontal position axis per keyframe interval, m (chassis sway, contact-point motion;
    without it a still or straight interval has a vanishing lateral variance: train-split NEES/3 1.9 with 0,
    0.38 with 2e-4, 0.35 with 5e-4; share above the 95 % bound 0.12, 0.020, 0.019)."""
    loose_rot_sigma_rad: float = 1.0
    """Sigma on the relative roll and pitch, which the wheels do not observe, rad."""
    loose_z_sigma_m: float = 1.0
    """Sigma on the relative height, which the wheels do not observe, m."""
    planar_prior: bool = True
    """Planar-motion prior: relative roll, pitch and height of the base between keyframes are zero, with the
    sigmas below instead of the loose ones (a robot on one floor; the chassis vibration is ~1e-4 rad, ~1e-5 m)."""
    planar_rot_sigma_rad: float = 2e-3
    """Sigma of the planar prior on the relative roll and pitch between keyframes, rad."""
    planar_z_sigma_m: float = 2e-3
    """Sigma of the planar prior on the relative height between keyframes, m."""
    huber_k: float | None = 1.345
    """Huber kernel width on the whitened error (a slip beyond the model is down-weighted); None: Gaussian."""

    def check(self, where: str) -> None:
        """Raise ``ConfigError`` naming the first field out of range."""
        require(self, where, positive(self, "speed_noise_scale", "yaw_rate_noise_scale", "loose_rot_sigma_rad",
                                      "loose_z_sigma_m", "planar_rot_sigma_rad", "planar_z_sigma_m") + [
            *((n, getattr(self, n) >= 0, "must be >= 0") for n in
              ("position_floor_m", "slip_speed_fraction", "slip_yaw_rate_fraction", "slip_yaw_rate_per_speed")),
            ("huber_k", self.huber_k is None or self.huber_k > 0, "must be > 0 or null (Gaussian)")])
