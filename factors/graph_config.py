"""Typed, documented config tree of the hybrid estimator (``run --mode graph``).

Override any field with ``RunOptions.params`` dotted keys, e.g. ``{"smoother.lag_s": 3.0}``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, Literal

from hybrid_tio.core.config_tree import positive, require, with_overrides
from hybrid_tio.factors.graph.camera_config import CameraFactorConfig
from hybrid_tio.factors.graph.foot_config import FootFactorConfig
from hybrid_tio.factors.graph.sensor_config import WheelFactorConfig
from hybrid_tio.factors.zv_detectors import DetectorParams, ZvDetectorConfig


@dataclass
class ImuConfig:
    """IMU preintegration and gap handling."""

    integration_sigma: float = 1e-4
    """Velocity-integration noise of the preintegration, m s^-1 Hz^-1/2 (GTSAM examples: 1e-4)."""
    noise_scale: float = 1.0
    """Multiplier on the datasheet white-noise densities (1 = as in sequence.yaml)."""
    gap_factor: float = 2.5
    """A sample interval longer than this many nominal periods is a gap (same as the sequence reader)."""
    max_gap_s: float = 0.5
    """Gaps up to this length are bridged by interpolation; longer gaps cut the IMU chain, s."""
    gap_noise_scale: float = 10.0
    """Sigma multiplier on the IMU white noise while bridging a gap."""
    saturation_noise_scale: float = 1e4
    """Sigma multiplier on the IMU white noise next to samples clipped at the sensor's range (the
    true rate is unknown there); the chi-square gate is also off for that keyframe."""

    def check(self, where: str) -> None:
        """Raise ``ConfigError`` naming the first field out of range."""
        require(self, where, positive(self, "integration_sigma", "noise_scale", "max_gap_s") + [
            ("gap_factor", self.gap_factor > 1, "must be > 1 nominal period"),
            ("gap_noise_scale", self.gap_noise_scale >= 1, "must be >= 1"),
            ("saturation_noise_scale", self.saturation_noise_scale >= 1, "must be >= 1")])


@dataclass
class PriorConfig:
    """Initial priors (and re-initialisation priors after a recovery or a cut)."""

    init_window_s: float = 0.5
    """Length of the first stationary accelerometer window used for roll and pitch, s."""
    rot_sigma_rad: float = 0.02
    """Prior sigma on roll and pitch at start when the first window is stationary, rad. Not the
    accelerometer bias sigma / g (0.002): the start attitude comes from the mean specific force, so its
    tilt error is exactly -bias / g, and a tilt prior that tight would count the bias prior twice (the
    tilt marginal was 1.4 mrad where the truth spreads 2 mrad; oracle robot runs: rotation ANEES/3 up
    to 2.6). Loose, the IMU factors and the bias prior share the tilt-bias split correctly."""
    rot_sigma_moving_rad: float = 0.05
    """Prior sigma on roll and pitch when the first window is not stationary (the mean specific
    force then holds motion too), rad."""
    yaw_sigma_rad: float = 1e-5
    """Prior sigma on yaw at start, rad (gauge: yaw is unobservable, so it is pinned, not estimated)."""
    pos_sigma_m: float = 1e-5
    """Prior sigma on position at start, m (gauge)."""
    vel_sigma_mps: float = 0.1
    """Prior sigma on velocity at start when the start is not stationary, m s^-1."""
    vel_sigma_static_mps: float = 0.01
    """Prior sigma on velocity at start when the first window is stationary, m s^-1."""
    accel_bias_sigma: float = 0.02
    """Prior sigma on the accelerometer bias, m s^-2 (the simulator's MTi-1 turn-on bias, 2 mg)."""
    gyro_bias_sigma: float = 0.0035
    """Prior sigma on the gyro bias, rad s^-1 (MTi-1 turn-on bias, 0.2 deg/s); its mean is the
    gyro mean when the start is stationary."""
    gyro_bias_from_still_start: bool = False
    """On a stationary start, take the gyro-bias prior sigma as the standard error of the first window's gyro mean
    (its samples' std / sqrt(n) per axis: about 1.7e-4 rad s^-1 for the simulator's MTi-1 at 200 Hz over 0.5 s)
    instead of ``gyro_bias_sigma``, the turn-on spread (the mean is the bias guess either way). The turn-on sigma
    is right only before the bias is measured: with it the yaw marginal grows with a z bias the window has already
    measured. Off by a rule set before the runs (on, it may not raise hand-held geometric-mean ATE by over 1 %).
    With the shipped network (``benchmarks/graph_consistency.py --model models/compact --sequences``): on the 16
    hand-held tuning walks (the 12 train and validation walks of the suite and 4 development walks), fused pose
    ANEES/6 in [0.5, 2.0] on 14 walks against 11, geometric-mean ATE 0.1323 against 0.1309 m (+1.1 %); on the 3
    robot validation sequences, ANEES/6 0.63 / 1.26 / 0.43 against 0.38 / 1.35 / 0.32, ATE 0.015 / 0.041 / 0.011
    against 0.016 / 0.049 / 0.010 m. A platform that sways slowly while "still" is not covered by the standard
    error."""
    reinit_inflation: float = 3.0
    """Sigma multiplier on the last marginals used as priors when re-initialising after a smoother failure."""
    reinit_rot_sigma_rad: float = 0.05
    """Rotation prior sigma on re-initialisation when no marginal is available, rad."""
    reinit_pos_sigma_m: float = 0.2
    """Position prior sigma on re-initialisation when no marginal is available, m."""
    reinit_vel_sigma_mps: float = 0.2
    """Velocity prior sigma on re-initialisation when no marginal is available, m s^-1."""
    cut_vel_sigma_mps: float = 1.0
    """Velocity prior sigma after a long IMU gap cut the chain, m s^-1 (the pose prior also grows by
    this times the gap length)."""

    def check(self, where: str) -> None:
        """Every window, sigma and inflation must be > 0 (a switch is not a number)."""
        require(self, where, positive(self, *(f.name for f in fields(self)
                                              if not isinstance(getattr(self, f.name), bool))))


@dataclass
class RelPoseConfig:
    """The learned (or oracle) relative-pose factor."""

    cov_scale: float = 1.0
    """Multiplier on every measurement covariance (the calibration study's global scale s*)."""
    robust: Literal["none", "huber", "cauchy"] = "none"
    """Robust kernel on the whitened error."""
    robust_k: float = 1.345
    """Kernel width on the whitened error (Huber 1.345, Cauchy 2.385 give 95 % efficiency)."""
    chi2_gate: float | None = 22.46
    """Drop a factor whose Mahalanobis error at the IMU prediction exceeds this (6 dof, 99.9 %: 22.46);
    None disables the gate."""
    max_span_s: float = 0.5
    """Relative poses spanning longer than this (a missing thermal stretch) are dropped, s."""
    gate_holdoff_s: float = 1.0
    """The gate is off for this long after a (re)start, when the prediction is still uncertain, s."""
    gate_max_consecutive: int = 3
    """After this many consecutive gated factors the gate admits the next one: a run of rejections
    means the IMU-only prediction has drifted, not that every measurement is an outlier (without this
    the gate locks out all measurements for the rest of the run)."""
    min_sigma_rot: float = 1e-4
    """Floor on rotation sigmas (eigenvalue clamp), rad."""
    min_sigma_trans: float = 1e-4
    """Floor on translation sigmas (eigenvalue clamp), m."""

    def check(self, where: str) -> None:
        """Raise ``ConfigError`` naming the first field out of range."""
        require(self, where, positive(self, "cov_scale", "robust_k", "max_span_s", "min_sigma_rot",
                                      "min_sigma_trans") + [
            ("chi2_gate", self.chi2_gate is None or self.chi2_gate > 0, "must be > 0 or null (no gate)"),
            ("gate_holdoff_s", self.gate_holdoff_s >= 0, "must be >= 0 s"),
            ("gate_max_consecutive", self.gate_max_consecutive >= 0, "must be >= 0")])


@dataclass
class StandstillConfig:
    """Zero-velocity detection on the body IMU (and wheels) and the standstill factors."""

    enabled: bool = True
    """Add standstill factors while stationary."""
    detector: ZvDetectorConfig = field(default_factory=lambda: ZvDetectorConfig(
        detector="shoe", shoe=DetectorParams(window=21, gamma=300.0), min_run_s=0.1))
    """SHOE on the body IMU with a 0.1 s window. Gamma is in noise-floor units: a still IMU with the
    simulator's turn-on gyro bias (0.2 deg/s) scores 20-60, walking or turning scores > 5000."""
    edge_margin_s: float = 0.15
    """Still runs are shortened by this much at both ends, s: the IMU and the wheels miss the first and
    last tens of ms of a smooth speed ramp (see ``factors.standstill``)."""
    min_fraction: float = 1.0
    """Fraction of a keyframe interval's IMU samples that must be still for a standstill."""
    wheel_sigmas: float = 4.0
    """Robot: a standstill also needs the interval's mean wheel speed and yaw rate within this many
    standard errors (the wheel sensor's noise / sqrt(samples)) of zero."""
    vel_sigma_mps: float = 1e-3
    """Sigma of the zero-velocity prior, m s^-1 (Kimera-VIO: 1e-3)."""
    rot_sigma_rad: float = 1e-4
    """Rotation sigma of the no-motion between-factor, rad (Kimera-VIO: 1e-4). Looser than the gyro's own
    white noise over a keyframe interval (3e-5 rad at 15 Hz), so after a pause the gyro bias, and with it
    the yaw marginal, stays wider than its error (yaw z ~0.2-0.6 with oracle measurements); 1e-5 fixes
    that on the simulator's perfectly still pauses but not on a platform that sways while standing."""
    pos_sigma_m: float = 1e-3
    """Translation sigma of the no-motion between-factor, m (Kimera-VIO: 1e-3)."""

    def check(self, where: str) -> None:
        """Raise ``ConfigError`` naming the first field out of range."""
        require(self, where, positive(self, "wheel_sigmas", "vel_sigma_mps", "rot_sigma_rad", "pos_sigma_m") + [
            ("min_fraction", 0 < self.min_fraction <= 1, "must be in (0, 1]"),
            ("edge_margin_s", self.edge_margin_s >= 0, "must be >= 0 s")])


@dataclass
class SmootherConfig:
    """Sliding-window smoother and keyframes."""

    lag_s: float = 5.0
    """Fixed lag of the IncrementalFixedLagSmoother, s."""
    output_delay_s: float = 4.5
    """A key's estimate and marginals are output once it is this old (capped at the lag), at the next batch
    (``marginalize_every_s``); it stays in the window until ``lag_s`` or its bucket's batch. Older keys' marginals
    cost more (deeper in the Bayes tree), but 4.5 s keeps
    nearly all of the 5 s window's smoothing, as the VIO baseline's output does. Chosen on the validation split
    of data/suite_v2 and a development walk (office, 160 s, seed 9811), graph ATE at 1.0 / 4.5 s:
    hh_corridor_4 0.128 / 0.112 m, hh_library_5 0.440 / 0.427, rb_lab_train_9 0.0184 / 0.0159,
    rb_corridor_train_8 0.0499 / 0.0485, rb_office_train_6 0.0109 / 0.0104, office walk 0.166 / 0.138;
    update p95 at most 18.6 ms at either, s."""
    marginalize_every_s: float = 3.0
    """0: every update marginalises the keys that have just become older than ``lag_s``, and reports those older
    than ``output_delay_s``. > 0: keys leave in batches, those of one ``marginalize_every_s`` bucket of time
    together, once the whole bucket is older than ``lag_s`` (the window then spans ``lag_s`` to ``lag_s +
    marginalize_every_s``), and keys are reported only when a new bucket starts, all at once. GTSAM's fixed-lag
    smoother re-eliminates the Bayes tree from the marginalised keys up to the newest on every marginalisation,
    and the first marginal after an update pays the tree's shortcut; batches pay both once per bucket
    (``benchmarks/bench_fixed_lag.py``, a bare Pose3 chain at 15 Hz: 0.8 / 1.9 / 4.1 / 8.2 ms per update at a
    lag of 1 / 2.5 / 5 / 10 s, 0.7 ms at 5 s in 1 s buckets; the first of 15 old keys' marginals 9.3 ms, the
    others 0.1-0.3 ms). Chosen with ``relinearize_partial_check`` on the 16 tuning walks (12 train and validation
    hand-held walks of data/suite_v2 and 4 development walks, the shipped model), against 0 without the check:
    geometric-mean ATE 0.1266 against 0.1309 m, fused pose ANEES/6 in [0.5, 2] on 13 against 11; robot validation
    geometric-mean ATE -2.0 %; on dev_lib_mis_40 (``simulate --scenario library --duration 40 --time-offset 1.5
    --seed 9832``, its network measurements from a file) median step 4.2 against 25.4 ms, p95 30.0 against
    43.1 ms, s."""
    factorization: Literal["QR", "CHOLESKY"] = "QR"
    """ISAM2 factorisation. QR survives the poorly conditioned re-initialisation priors (1 m) where
    Cholesky reports an indeterminate system; Cholesky is ~0.3 ms faster per update."""
    relinearize_threshold: float = 0.01
    """ISAM2 relinearisation threshold of rotations (rad: the keyframe attitudes, the foot heading) and of the IMU
    biases; positions and velocities have their own. GTSAM's default 0.1 for every variable is faster with batches
    (dev_lib_mis_40, 3 s buckets: p95 step 19.6 against 40.4 ms) but keeps a wrong linearisation point too long: a
    robot that starts at 0.5 m/s against a velocity prior of 0 +- 0.1 (tests/test_graph_sensors.py) ends with ATE
    0.047 against 0.0067 m. 0.1 for positions and velocities only keeps that case right. 0.001 (2026-12-25, the
    shipped model, default sensors) cut a new benign corridor walk's ATE from 0.256 to 0.064 m (seed 9302, a
    diagnosis, so not a test of it), but over the 16 train and validation runs of paper-plus the geometric-mean ATE
    ratio was 0.971 (worst run +5.6 %), short of the <= 0.97 set before the runs: not adopted. With oracle
    measurements (``benchmarks/graph_consistency.py --oracle 0.005,0.02``) that walk shows a linearisation failure
    of the estimator: with its 12.6 ms offset error, ATE 0.205 m and pose ANEES/6 2.02 at 0.01, 0.062 m and 0.58 at
    0.001 (0.062 m and 0.62 at 0.01 with the true offset). A second rule, on the 16 train and validation runs with
    the oracle, was met for consistency and accuracy (pose ANEES/6 in [0.5, 2] on 14 runs either way, geometric
    mean ATE ratio 0.998) but not for time: ``benchmarks/bench_graph.py --duration 60 --timing-runs 3 --runs 1
    --sensors imu,thermal,foot,rgb [--set smoother.relinearize_threshold=0.001]`` gave a network update p95 of
    22.65 ms against 13.49 ms (one session, load average 0.85-1.09), over the 20 ms budget: not adopted."""
    relinearize_position_threshold_m: float = 0.1
    """ISAM2 relinearisation threshold of positions: the translation of the keyframe poses and the foot points, m.
    A learned relative pose or a foot point moves the whole window's positions by centimetres, and at 0.01 nearly
    every update relinearised most of the window: ``benchmarks/bench_graph.py --timing-runs 3`` (the shipped
    network) gave a p95 step of 20.3 against 23.9 ms at 0.01, with the oracle 7.6 against 29.2 ms. Chosen by a rule
    set before the runs: the faster of the two candidates that kept the accuracy, against 0.05 for positions and
    velocities (p95 step 31.3 against 17.9 ms, one run each on that walk's network measurements from a file). On
    the 16 tuning walks (12 train and validation hand-held walks of data/suite_v2,
    4 development walks) geometric-mean ATE 0.1267 against 0.1266 m, fused pose ANEES/6 in [0.5, 2] on 13 either
    way; the 3 robot validation sequences 0.0199 m either way; the robot case above passes."""
    relinearize_velocity_threshold_mps: float = 0.1
    """ISAM2 relinearisation threshold of the keyframe velocities, m s^-1 (chosen with the position's, above)."""
    relinearize_partial_check: bool = True
    """ISAM2's ``enablePartialRelinearizationCheck``: only the keys of the cliques an update touches are checked
    for relinearisation, so a drifting old key does not re-eliminate the tree from it to the newest at every step.
    On dev_lib_mis_40 with 3 s buckets: steps above 20 ms 10.0 against 27.9 %, mean 8.1 against 15.0 ms; the
    robot case above 0.0067 m either way."""
    relinearize_skip: int = 1
    """ISAM2 relinearise every this many updates. GTSAM's default 10 was no faster without batches (median step
    24.0 against 24.3 ms on dev_lib_mis_40), and with 2 s batches and threshold 0.1 gave p95 29.1 against 26.0 ms."""
    keyframe_stride: int = 1
    """Relative poses per keyframe: the oracle draws its poses over every n-th thermal frame; the network's (and a
    measurements file's) n consecutive poses are composed into one (``core.relpose.compose_runs``: first-order
    covariance of independent errors) before they enter the graph, so the graph takes 1/n of the steps.
    ``measurements.csv`` keeps the source's own poses. With the shipped model, 2 against 1: median step 15.3
    against 24.3 ms and whole run 21.2 against 32.5 s on dev_lib_mis_40, but ATE 0.119 against 0.081 m, and 0.101
    against 0.085 / 0.436 against 0.387 m on hh_corridor_3 / hh_office_1 (train); 3 gave 0.142 m on the first."""
    max_keyframe_gap_s: float = 0.5
    """Where no measurement arrives for longer than this, IMU-only keyframes are inserted, s."""
    imu_only_period_s: float = 0.2
    """Spacing of IMU-only keyframes, s."""
    lag_margin_s: float = 0.2
    """A factor is only added when all its keys are younger than ``lag_s - lag_margin_s``."""

    def check(self, where: str) -> None:
        """Raise ``ConfigError`` naming the first field out of range."""
        require(self, where, positive(self, "lag_s", "max_keyframe_gap_s", "imu_only_period_s") + [
            ("output_delay_s", self.output_delay_s >= 0, "must be >= 0 s"),
            ("marginalize_every_s", self.marginalize_every_s >= 0, "must be >= 0 s"),
            ("relinearize_threshold", self.relinearize_threshold >= 0, "must be >= 0"),
            ("relinearize_position_threshold_m", self.relinearize_position_threshold_m >= 0, "must be >= 0 m"),
            ("relinearize_velocity_threshold_mps", self.relinearize_velocity_threshold_mps >= 0,
             "must be >= 0 m s^-1"),
            ("relinearize_skip", self.relinearize_skip >= 1, "must be >= 1"),
            ("keyframe_stride", self.keyframe_stride >= 1, "must be >= 1"),
            ("lag_margin_s", 0 <= self.lag_margin_s < self.lag_s, "must be in [0, lag_s) s")])


@dataclass
class NucConfig:
    """Detection of NUC freezes from the thermal stream and their effect on learned factors."""

    enabled: bool = True
    """Detect freezes and act on factors that span them."""
    stride: int = 4
    """Pixel subsampling of frames for the comparison (every n-th row and column)."""
    freeze_ratio: float = 0.25
    """A frame is frozen when its mean absolute change is below this fraction of the stream's noise
    floor (10th percentile of the changes; live frames carry a few counts of temporal noise)."""
    abs_floor_counts: float = 0.5
    """A change below this many counts is always frozen, counts."""
    margin_s: float = 0.05
    """Freeze intervals are widened by this much on each side, s."""
    action: Literal["drop", "inflate"] = "drop"
    """What to do with learned factors spanning a freeze."""
    inflate: float = 100.0
    """Covariance multiplier when ``action`` is ``inflate``."""

    def check(self, where: str) -> None:
        """Raise ``ConfigError`` naming the first field out of range."""
        require(self, where, positive(self, "freeze_ratio", "inflate") + [
            ("stride", self.stride >= 1, "must be >= 1"),
            ("abs_floor_counts", self.abs_floor_counts >= 0, "must be >= 0 counts"),
            ("margin_s", self.margin_s >= 0, "must be >= 0 s")])


@dataclass
class TimeOffsetConfig:
    """Camera-IMU time offset (recorded IMU stamps = true time + offset)."""

    mode: Literal["estimate", "fixed"] = "estimate"
    """estimate: from rotations vs gyro; fixed: use ``value_s``."""
    source: Literal["images", "measurements"] = "images"
    """Rotations compared with the gyro. images: global thermal-image shifts
    (``factors.image_rotation``), independent of the IMU, or on a robot its wheel odometry (``factors.clock``);
    measurements: the relative poses fed to the
    graph. The network reads the IMU itself, so its rotations follow the IMU clock and hide an offset:
    use measurements only for IMU-free sources (the oracle). When the images leave the offset
    unobservable (no texture, no turns) the oracle's measurements are tried next; the network's never."""
    value_s: float = 0.0
    """Offset used when ``mode`` is fixed, s."""
    search_s: float = 2.5
    """Half-width of the search range, s (sequences have 1-2 s misalignment)."""
    coarse_step_s: float = 0.005
    """Grid step of the coarse search, s."""
    min_separation: float = 100.0
    """The estimate is accepted only when (median cost - best cost) x windows reaches this (a
    chi-square log-likelihood gap; a turn contributes ~20 per window); otherwise the motion does not
    make the offset observable and 0 is used (with an event)."""
    min_turning_windows: int = 80
    """An estimate from the images also needs this many windows turning by more than ``turning_rad``: the
    offset is seen only through rotation, and a short or mostly still stretch aliases. Chosen with
    ``min_separation_per_window`` on paper-plus's hand-held train and validation sequences only
    (``benchmarks/time_offset_thresholds.py SUITE --tolerance 0.2 --margin 1.2``: 520 estimates from 10 walks,
    whole and cropped to 8-40 s, shifted by -0.7..+1.9 s): the grid point that accepts no alias (an error above
    0.2 s) and keeps the most estimates, its gap per window times 1.2. 259 accepted; error RMS 20.0 ms, p95 40.2
    ms, worst 74.2 ms, growing as the recording shortens (``estimate_sigma_root_s``). The thresholds before (100
    turning windows, 2.0 per window, chosen for no error above 35 ms on the paper suite) accepted two 20 s crops
    wrong by 4.9 and 5.0 s there (gaps per window 2.14 and 2.51); the 35 ms rule on paper-plus (120, 6.25) would
    refuse 11 of the 20 hand-held new walks of the issue tables (gaps per window 3.7-7.7), 3 of the 5 misaligned
    ones among them, whose errors are 0.4-36 ms. Whole sequences are accepted alike either way (36 of 40)."""
    turning_rad: float = 0.02
    """Rotation of a window that counts as turning, rad."""
    min_separation_per_window: float = 3.3
    """The same gap per window must also reach this: a long stretch of weak evidence must not pass on
    its length alone. See ``min_turning_windows``: the largest gap per window of an accepted alias there was 2.51
    (2.75 on the grid), times a margin of 1.2."""
    images_on_robot: bool = False
    """Trust the image estimate on a robot. Off: of the robot's train and validation estimates passing the hand-held
    thresholds of the time (100 turning windows, 2.0 per window), 5 of 10 were 93-108 ms wrong, and the best
    robot-only thresholds (a gap of 6.25 per window) keep 1 of 1196 (a slow planar robot's image shifts are
    dominated by parallax), so a robot's offset comes from its wheel odometry (``wheel_*``), another IMU-free
    source, or is reported unobservable."""
    wheel_window_s: float = 0.1
    """Length of the wheel-odometry rotation windows compared with the gyro on a robot
    (``factors.wheel_rotation``), s."""
    wheel_sigma_rad: float = 1.0e-3
    """Per-axis sigma of a wheel window's rotation against the gyro's, rad: wheel yaw-rate noise, gyro noise and
    gyro bias over ``wheel_window_s`` (the RMS residual per axis at the true offset was 0.4-1.3 mrad on the
    training robot rb_lab_train_1)."""
    wheel_min_turning_windows: int = 30
    """``min_turning_windows`` for the wheel source (robots). With ``wheel_min_separation_per_window`` chosen on
    the suite's train and validation robots (``benchmarks/time_offset_thresholds.py data/suite --source wheel``:
    1196 estimates from 23 robots, simulated at d2c7525, cropped to 8-40 s and shifted by -0.7..+1.9 s) as the
    grid point accepting no error above 35 ms that keeps the most: 630 accepted, median error 1.8 ms, p95 9.2 ms,
    worst 22.5 ms."""
    wheel_min_separation_per_window: float = 7.75
    """``min_separation_per_window`` for the wheel source (robots); see ``wheel_min_turning_windows``."""
    wheel_agreement_s: float = 0.035
    """A wheel estimate that misses the two thresholds above is still kept when the thermal images' estimate (no
    thresholds: two IMU-free sources) lies within this of it, s, and the wheel evidence reaches
    ``wheel_agreement_min_separation_per_window`` and ``min_separation``; 0 turns the check off."""
    wheel_agreement_min_separation_per_window: float = 3.0
    """The wheel's gap per window for an estimate the images confirm. ``benchmarks/time_offset_thresholds.py
    data/suite_v2 --source agreement`` (the same 1196 train and validation robot estimates, paired with the images'
    over each crop): no confirmed estimate is wrong by more than 35 ms even at 0 (``min_separation`` alone refuses
    the one wrong agreement, an 8 s crop of rb_lab_train_2 that barely turns, where both sources found the same
    1.19 s alias); 3.0 keeps a margin and accepts 693 estimates instead of the wheel thresholds' 630 (worst error
    22.5 ms)."""
    estimate_sigma_root_s: float = 0.103
    """One-sigma error of an estimated offset from the images or the measurements times the square root of the
    time its windows span, s^1.5: ``sigma = estimate_sigma_root_s / sqrt(span_s)`` (``OffsetEstimate.span_s``;
    16 ms for 40 s, 8 ms for 160 s). It widens the output pose marginals by ``sigma^2 xi xi^T``
    (``time_offset.offset_pose_covariance``; the state at camera time t is the motion at t + error), since the
    graph fuses the offset as if exact. Not applied to a fixed or unobservable offset; 0 turns it off. Fitted on
    the 259 estimates accepted at these thresholds (``benchmarks/time_offset_thresholds.py SUITE --tolerance 0.2
    --margin 1.2``, paper-plus's hand-held train and validation): the RMS of ``error x sqrt(span)`` is 0.103, and
    the errors so normalised have an RMS of 1.33 / 0.84 / 0.97 / 1.09 / 0.84 for 8 / 12 / 20 / 40 s crops and whole
    sequences, against 2.43 / 1.25 / 1.11 / 0.89 / 0.42 for one constant (20.0 ms). The constant before was 10 ms;
    with oracle measurements a 7.6 ms error had made a hand-held corridor's fused pose ANEES/6 2.3, against 0.7
    with the true offset."""
    wheel_estimate_sigma_s: float = 0.005
    """The same for an offset from a robot's wheels (``wheel``, ``wheel+images``), s: RMS error 4.7 ms of the 693
    train and validation robot estimates accepted (``--source agreement``)."""
    measurements_imu_free: bool = False
    """A ``--measurements`` file's rotations do not come from the IMU (e.g. an oracle's), so they may
    carry the offset when the images do not. Off by default: a network's file follows the IMU clock."""

    def error_sigma_s(self, source: str | None, span_s: float) -> float:
        """The one-sigma error (s) of an observable estimate from ``source`` (``images``, ``measurements``,
        ``wheel``, ``wheel+images``) over windows spanning ``span_s`` (s, > 0)."""
        if source in ("wheel", "wheel+images"):
            return self.wheel_estimate_sigma_s
        if span_s <= 0:
            raise ValueError(f"span_s {span_s} of an observable estimate must be > 0")
        return self.estimate_sigma_root_s / math.sqrt(span_s)

    def check(self, where: str) -> None:
        """Raise ``ConfigError`` naming the first field out of range."""
        require(self, where, positive(self, "search_s", "coarse_step_s", "wheel_window_s", "wheel_sigma_rad") + [
            ("value_s", math.isfinite(self.value_s), "must be finite"),
            ("coarse_step_s", self.coarse_step_s < self.search_s, "must be < search_s"),
            *((name, getattr(self, name) >= 0, "must be >= 0") for name in
              ("min_separation", "min_turning_windows", "turning_rad", "min_separation_per_window",
               "wheel_min_turning_windows", "wheel_min_separation_per_window", "wheel_agreement_s",
               "wheel_agreement_min_separation_per_window", "estimate_sigma_root_s", "wheel_estimate_sigma_s"))])


@dataclass
class GraphConfig:
    """The whole hybrid estimator."""

    imu: ImuConfig = field(default_factory=ImuConfig)
    """IMU preintegration."""
    prior: PriorConfig = field(default_factory=PriorConfig)
    """Initial and re-initialisation priors."""
    relpose: RelPoseConfig = field(default_factory=RelPoseConfig)
    """Relative-pose factors."""
    standstill: StandstillConfig = field(default_factory=StandstillConfig)
    """Zero-velocity handling."""
    smoother: SmootherConfig = field(default_factory=SmootherConfig)
    """Fixed-lag smoother."""
    nuc: NucConfig = field(default_factory=NucConfig)
    """NUC freezes."""
    time_offset: TimeOffsetConfig = field(default_factory=TimeOffsetConfig)
    """Camera-IMU time offset."""
    camera: CameraFactorConfig = field(default_factory=CameraFactorConfig)
    """Camera tracks while the tracker is healthy, as translation directions or smart projection factors (sensor
    ``rgb``)."""
    sensors: str | None = None
    """Comma-separated sensors to fuse, from ``imu,thermal,wheel,foot,rgb`` (``run --sensors``); None: the ones
    the sequence has of ``factors.graph.sensor_config.DEFAULT_SENSORS`` for its platform (hand-held
    ``imu,thermal,foot,rgb``, robot ``imu,thermal,wheel``).
    A declared sensor the sequence lacks is a ``DataError``."""
    wheel: WheelFactorConfig = field(default_factory=WheelFactorConfig)
    """Wheel odometry factors (robot)."""
    foot: FootFactorConfig = field(default_factory=FootFactorConfig)
    """Foot IMU factors (hand-held): foot points at the stances, their displacements and the body-foot separation."""


def graph_config_from_params(params: dict[str, Any] | None) -> GraphConfig:
    """Defaults with dotted-key overrides applied, e.g. ``{"smoother.lag_s": 3.0}`` (see ``with_overrides``)."""
    return with_overrides(GraphConfig(), params, "graph params")
