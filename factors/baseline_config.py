"""Typed config trees of the classical baselines (``run --mode zupt|vio|imu|wheel``).

``RunOptions.params`` overrides any field with a dotted key, e.g. ``{"detector.detector": "shoe",
"ekf.zupt_sigma": 0.02}``; see ``with_overrides``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Literal

from hybrid_tio.core.config_tree import positive, require
from hybrid_tio.factors.graph_config import StandstillConfig
from hybrid_tio.factors.zv_detectors import DetectorParams, ZvDetectorConfig


@dataclass
class StaticInitConfig:
    """Static initialisation from the first stationary window."""

    window_s: float = 0.5
    """Shortest still stretch accepted for initialisation, s."""
    search_s: float = 10.0
    """How far into the record the still stretch is searched for, s."""
    detector: ZvDetectorConfig = field(
        default_factory=lambda: ZvDetectorConfig(detector="shoe", shoe=DetectorParams(15, 300.0)))
    """Stillness test used to find the window (SHOE over 15 samples; lenient, because the unknown
    gyro bias itself raises the statistic: 0.01 rad/s is ~100 at MEMS noise levels)."""

    def check(self, where: str) -> None:
        """Raise ``ConfigError`` naming the first field out of range."""
        require(self, where, positive(self, "window_s") + [
            ("search_s", self.search_s >= self.window_s, "must be >= window_s s")])


@dataclass
class ClockConfig:
    """The clock the output poses are on (``factors/clock.py``): the camera's, as the graph's and the ground truth's."""

    offset: Literal["auto", "none"] | float = "auto"
    """Body-IMU clock offset (recorded IMU stamp = camera time + offset): auto: estimated from thermal-image
    rotations vs the gyro as in the graph (0 when the motion leaves it unobservable, and on a robot, whose
    image estimate is not trusted: ``time_offset.images_on_robot``); none: the raw IMU clock; a number: that
    offset, s."""
    foot_offset: Literal["body"] | float = "body"
    """Foot-IMU clock offset: body: the body IMU's clock (docs/format.md), or the foot IMU's own, s."""

    def check(self, where: str) -> None:
        """Raise ``ConfigError`` for a value that is neither a keyword nor a finite number of seconds."""
        require(self, where, [
            (name, value in keywords or (isinstance(value, (int, float)) and not isinstance(value, bool)
                                         and math.isfinite(value)), f"must be {' or '.join(keywords)} or finite s")
            for name, value, keywords in (("offset", self.offset, ("auto", "none")),
                                          ("foot_offset", self.foot_offset, ("body",)))])


@dataclass
class StrapdownConfig:
    """IMU-only strapdown integration (``--mode imu``)."""

    init: StaticInitConfig = field(default_factory=StaticInitConfig)
    """Static initialisation (roll, pitch and gyro bias from the first still window; yaw = 0)."""
    output_rate_hz: float = 50.0
    """Rate of the output trajectory, Hz."""
    clock: ClockConfig = field(default_factory=ClockConfig)
    """Camera-IMU clock offset applied before estimation: poses come out on the camera clock."""

    def check(self, where: str) -> None:
        """Raise ``ConfigError`` naming the first field out of range."""
        require(self, where, positive(self, "output_rate_hz"))


@dataclass
class EkfConfig:
    """15-state error-state EKF [dp, dv, dtheta (world), b_a, b_g] of the ZUPT-aided INS."""

    zupt_sigma: float = 0.01
    """ZUPT measurement sigma per axis, m s^-1 (OpenShoe / pyshoe: 0.01)."""
    accel_noise_scale: float = 1.0
    """Multiplier on the foot IMU's accelerometer noise density in the process noise."""
    gyro_noise_scale: float = 1.0
    """Multiplier on the foot IMU's gyro noise density in the process noise."""
    init_sigma_attitude: float = 0.01
    """Initial roll/pitch sigma, rad (from the static window)."""
    init_sigma_yaw: float = 1.0e-4
    """Initial yaw sigma, rad (yaw is defined as 0 at the start)."""
    init_sigma_velocity: float = 0.01
    """Initial velocity sigma, m s^-1."""
    init_sigma_accel_bias: float = 0.05
    """Initial accelerometer-bias sigma, m s^-2."""
    init_sigma_gyro_bias: float = 1.0e-3
    """Initial gyro-bias sigma after the static estimate, rad s^-1."""

    def check(self, where: str) -> None:
        """Every sigma and noise scale must be > 0."""
        require(self, where, positive(self, *(f.name for f in fields(self))))


@dataclass
class ZuptConfig:
    """ZUPT-aided INS on the foot IMU (``--mode zupt``)."""

    detector: ZvDetectorConfig = field(default_factory=ZvDetectorConfig)
    """Zero-velocity detector driving the updates (default: the gait-adaptive one)."""
    ekf: EkfConfig = field(default_factory=EkfConfig)
    """Error-state EKF noise settings."""
    init: StaticInitConfig = field(default_factory=StaticInitConfig)
    """Static initialisation of the foot IMU (the foot stands still before the first step)."""
    output_rate_hz: float = 50.0
    """Rate of the output trajectory (the foot track, INS heading), Hz."""
    clock: ClockConfig = field(default_factory=ClockConfig)
    """Camera-IMU clock offset applied before estimation: poses come out on the camera clock."""

    def check(self, where: str) -> None:
        """Raise ``ConfigError`` naming the first field out of range."""
        require(self, where, positive(self, "output_rate_hz"))


@dataclass
class WheelImuConfig:
    """Planar wheel + gyro EKF [x, y, yaw, gyro yaw-rate bias] (``--mode wheel``)."""

    gyro_noise_scale: float = 1.0
    """Multiplier on the body gyro noise density for the yaw process noise."""
    speed_noise_scale: float = 1.0
    """Multiplier on the wheel speed noise for the position process noise."""
    yaw_rate_noise_scale: float = 1.0
    """Multiplier on the wheel yaw-rate noise of the bias-observing update."""
    init_sigma_gyro_bias: float = 0.01
    """Initial sigma of the vertical gyro bias, rad s^-1."""
    init: StaticInitConfig = field(default_factory=StaticInitConfig)
    """Static initialisation (gyro bias and base tilt check)."""
    output_rate_hz: float = 50.0
    """Rate of the output trajectory, Hz."""
    clock: ClockConfig = field(default_factory=ClockConfig)
    """Camera-IMU clock offset applied before estimation: poses come out on the camera clock."""

    def check(self, where: str) -> None:
        """Raise ``ConfigError`` naming the first field out of range."""
        require(self, where, positive(self, "gyro_noise_scale", "speed_noise_scale", "yaw_rate_noise_scale",
                                      "init_sigma_gyro_bias", "output_rate_hz"))


@dataclass
class FrontendConfig:
    """KLT front end (Shi-Tomasi corners, pyramidal Lucas-Kanade, essential-matrix RANSAC)."""

    max_features: int = 150
    """Features kept per frame (Kimera: 300 at 752x480; fewer at low resolution)."""
    grid_cols: int = 4
    """Detection grid columns: each cell gets an equal share of ``max_features`` (Kimera-style bucketing)."""
    grid_rows: int = 3
    """Detection grid rows."""
    quality_level: float = 0.01
    """Shi-Tomasi quality level (fraction of the best corner score)."""
    min_distance_frac: float = 0.04
    """Minimum corner spacing as a fraction of the image width."""
    block_size: int = 5
    """Shi-Tomasi block size, px."""
    klt_window: int = 15
    """KLT window side, px (Kimera: 24 at 752 px wide)."""
    klt_levels: int = 3
    """KLT pyramid levels."""
    ransac_threshold_frac: float = 0.01
    """RANSAC threshold (essential matrix and 2-point) in normalised image units, i.e. px / focal
    length (1.5 px at f = 154 px); tighter thresholds starve noisy thermal tracks (0.003 cut half of
    them every frame on the simulated suite)."""
    ransac_iterations: int = 200
    """RANSAC iterations: frame-to-frame 5-point essential matrix (at most) and keyframe 2-point
    (gyro rotation given); bounds the time spent on frames of pure noise (smoke, darkness)."""
    clip_percentile: float = 1.0
    """Thermal 16->8 bit: percent of pixels clipped at each end of the histogram."""
    clahe_clip: float = 2.0
    """Thermal CLAHE clip limit."""
    clahe_tiles: int = 4
    """Thermal CLAHE tile grid (tiles per side)."""

    def check(self, where: str) -> None:
        """Raise ``ConfigError`` naming the first field out of range."""
        require(self, where, positive(self, "max_features", "grid_cols", "grid_rows", "block_size",
                                      "ransac_threshold_frac", "ransac_iterations", "clahe_clip", "clahe_tiles") + [
            ("quality_level", 0 < self.quality_level <= 1, "must be in (0, 1]"),
            ("min_distance_frac", self.min_distance_frac >= 0, "must be >= 0"),
            ("klt_window", self.klt_window >= 3, "must be >= 3 px"),
            ("klt_levels", self.klt_levels >= 0, "must be >= 0"),
            ("clip_percentile", 0 <= self.clip_percentile < 50, "must be in [0, 50) %")])


@dataclass
class VioConfig:
    """Kimera-like monocular VIO on GTSAM (``--mode vio``)."""

    frontend: FrontendConfig = field(default_factory=FrontendConfig)
    """Feature tracking."""
    keyframe_s: float = 0.2
    """Keyframe spacing, s (every frame is tracked; smart factors get keyframe observations)."""
    integration_sigma: float = 1.0e-3
    """Preintegration velocity-to-position integration noise, m s^-1 Hz^-1/2 (GTSAM examples: 1e-4;
    1e-3 keeps iSAM2's Cholesky away from IndeterminantLinearSystem on IMU-only stretches)."""
    pixel_sigma: float = 1.0
    """Smart-factor pixel noise, px (Kimera: 3 px at 752x480; ~1 px at 128x96-class images)."""
    landmark_distance_threshold: float = 20.0
    """Smart-factor landmark distance limit, m (Kimera: 20)."""
    outlier_threshold_frac: float = 8.0 / 752.0
    """Smart-factor dynamic outlier rejection threshold, fraction of image width (Kimera: 8 px)."""
    min_track_keyframes: int = 3
    """Keyframe observations before a track's smart factor enters the graph."""
    horizon_s: float = 6.0
    """Fixed-lag smoother horizon, s (Kimera: about 6)."""
    min_tracked: int = 15
    """Fewer tracked features than this in a keyframe marks it lost."""
    imu_consistency_max: float = 5.0
    """Largest error (0.5 chi^2, 15 dof) of the newest IMU factors accepted after an update with
    vision; above it the vision is fighting the IMU (KLT outliers, wrong scale), the update is
    rejected, the window restarts from the IMU prediction and the keyframe counts as lost
    (good updates stay below 0.5 on the simulated suite; a bad thermal one reached 27)."""
    consistency_keyframes: int = 5
    """Newest IMU factors checked against ``imu_consistency_max``."""
    recover_keyframes: int = 3
    """Consecutive good keyframes needed to leave the lost state."""
    prior_sigma_pose: float = 1.0e-3
    """Initial pose prior sigma (rotation rad, translation m)."""
    prior_sigma_velocity: float = 0.05
    """Initial velocity prior sigma, m s^-1."""
    prior_sigma_accel_bias: float = 0.05
    """Initial accelerometer-bias prior sigma, m s^-2 (the static start does not separate it from tilt)."""
    prior_sigma_gyro_bias: float = 1.0e-3
    """Initial gyro-bias prior sigma around the static-window mean, rad s^-1."""
    restart_sigma_accel_bias: float = 0.02
    """Accelerometer-bias prior sigma when the window restarts from its last estimate, m s^-2."""
    restart_sigma_gyro_bias: float = 5.0e-4
    """Gyro-bias prior sigma when the window restarts, rad s^-1: a restart must not let bad vision
    re-learn the gyro bias (a wrong one tilts the gravity estimate and the velocity runs away)."""
    init: StaticInitConfig = field(default_factory=StaticInitConfig)
    """Static initialisation (roll, pitch and gyro bias)."""
    standstill: StandstillConfig = field(default_factory=StandstillConfig)
    """Zero-velocity prior + no-motion factor on still keyframe intervals (as Kimera-VIO), shared
    with the graph mode."""
    clock: ClockConfig = field(default_factory=ClockConfig)
    """Camera-IMU clock offset applied before estimation: poses come out on the camera clock."""

    def check(self, where: str) -> None:
        """Raise ``ConfigError`` naming the first field out of range."""
        require(self, where, positive(self, "keyframe_s", "integration_sigma", "pixel_sigma",
                                      "landmark_distance_threshold", "outlier_threshold_frac", "imu_consistency_max",
                                      "consistency_keyframes", "recover_keyframes", "prior_sigma_pose",
                                      "prior_sigma_velocity", "prior_sigma_accel_bias", "prior_sigma_gyro_bias",
                                      "restart_sigma_accel_bias", "restart_sigma_gyro_bias") + [
            ("min_track_keyframes", self.min_track_keyframes >= 2, "must be >= 2 keyframes"),
            ("horizon_s", self.horizon_s > 2 * self.keyframe_s, "must be > 2 keyframe_s s"),
            ("min_tracked", self.min_tracked >= 0, "must be >= 0")])


