"""Config of the graph's camera source (``factors/graph/camera_source.py``): node ``camera`` of
:class:`~hybrid_tio.factors.graph_config.GraphConfig`; override with dotted keys, e.g. ``{"camera.max_landmarks": 30}``.
The front end is the VIO's (``FrontendConfig`` defaults); the smart-factor fields mean what ``VioConfig``'s do.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from hybrid_tio.core.config_tree import positive, require
from hybrid_tio.factors.smart_tracks import Linearization


@dataclass
class DirectionFactorConfig:
    """Translation directions between camera keyframes (``factors/graph/direction_source.py``): the previous
    camera keyframe's features tracked into this one (KLT, positions predicted by the gyro), the 2-point RANSAC
    given the gyro's rotation, the direction refined on its inliers, one 2-dof factor per keyframe pair."""

    keyframe_s: float = 0.4
    """Spacing of the camera keyframes that are tracked and measured, s (only these frames are decoded and tracked:
    the cost of this source); longer while there is too little parallax (``min_parallax_px``)."""
    max_keyframe_s: float = 1.2
    """Longest a camera keyframe is held for want of parallax, s; then the pair gives no measurement and the next
    chain link starts."""
    max_rotation_rad: float = 0.17
    """A camera keyframe comes earlier once the gyro has turned this much since the previous one, rad: in a fast turn
    the previous keyframe's features leave the view (hand-held turns reach 40 deg in 0.4 s)."""
    inlier_threshold_px: float = 1.2
    """2-point RANSAC inlier threshold on the epipolar distance, px. 0.5 (with ``min_inlier_fraction`` 0.5 or 0.7)
    cut the median direction error on paper-plus's benign training runs from 1.26 to 0.92-0.95 deg and p90 from
    4.1 to 2.3-2.4 deg (``benchmarks/direction_noise.py``), but in exploratory validation runs (the earlier chordal
    error) moved graph ATE on hh_library_5 from 0.201 to 0.284-0.375 m (hh_corridor_4: 0.084 -> 0.098 / 0.054 m):
    the default stays."""
    min_inliers: int = 25
    """Fewer 2-point RANSAC inliers: no measurement, the camera counts as lost."""
    min_inlier_fraction: float = 0.7
    """A smaller share of the tracked features among the inliers: no measurement, lost (KLT on frames of noise,
    thick smoke or darkness, still tracks, but few tracks agree on one direction)."""
    min_parallax_px: float = 1.0
    """A smaller median rotation-compensated flow of the inliers: the keyframe is held and the next graph keyframe
    measured against it (up to ``max_keyframe_s`` or a ``max_rotation_rad`` turn; then no measurement: the direction
    is unobservable without translation; not a loss)."""
    sigma_scale: float = 5.4
    """Multiplier on the direction's least-squares standard deviation (from the inliers' Sampson residuals), fitted on
    paper-plus's benign training walks and robot runs (``benchmarks/direction_noise.py SUITE --split train
    --condition benign``): at 5.4, 2442 pairs, median error 1.18 deg, p90 4.05 deg, 5.0 % of the NEES beyond the 2-dof
    95 % bound (that share's fit: 5.31). The errors are heavy-tailed: the median NEES is 0.18 of the chi-square median
    (its fit: 2.26), and the mean NEES/2 is 1.20, carried by a few pairs (its fit, 5.91, moved by 0.5 between two
    revisions that changed single pairs). Fitting the core (2.5) moved graph ATE with RGB on the train and validation
    walks by -28 % to +41 % against 5.4 (hh_corridor_3 0.115 -> 0.083 m, hh_library_5 0.215 -> 0.303 m, at
    ``huber_k`` 1.345): no better; the tails are left to ``huber_k``."""
    cauchy_px: float | None = None
    """Width of a Cauchy loss on the inliers' Sampson residuals in the direction's refinement, px; None: least
    squares. At 0.5 the directions are more accurate per pair (the benign training runs above: median 0.98 deg, p90
    3.19 deg; 0.3: 0.95 / 2.95 deg), but the graph is not: with RGB on the hand-held train and validation walks the
    geometric mean of the ATE ratios to the graph without RGB was 0.81 against 0.75 without it (both at ``huber_k``
    1.345)."""
    min_sigma_rad: float = 0.005
    """Floor on each direction standard deviation, rad."""
    huber_k: float | None = 0.5
    """Huber kernel width on the whitened error; None: Gaussian. With the heavy tails above, 0.5 against 1.345 took
    the hand-held training and validation walks' geometric-mean ATE ratio (with / without RGB) from 0.75 to 0.78 but
    the worst walk from +44 % (hh_corridor_3, 0.080 -> 0.115 m) to +6 % (0.085 m), and the robots' from 1.19 to 1.03
    (the dark rb_lab_train_9 0.026 -> 0.018 m, against 0.014 m without RGB). The graph is sensitive to this width:
    on a new 40 s corridor walk (seed 9301, not used to choose) 0.5 gave 0.190 m and 1.345 gave 0.045 m (0.129 m
    without RGB), the path 1.9 % too long at 0.5."""
    chi2_gate: float | None = 13.8
    """A measurement whose squared Mahalanobis distance to the predicted direction (measurement plus prediction
    covariance, 2 dof) exceeds this is rejected (13.8: 0.1 % for a true one); None: no gate."""
    recover_keyframes: int = 1
    """Consecutive healthy camera keyframe pairs before measurements are fused again after a loss (1: every pair is
    judged on its own)."""

    def check(self, where: str) -> None:
        """Raise ``ConfigError`` naming the first field out of range."""
        require(self, where, positive(self, "keyframe_s", "max_keyframe_s", "max_rotation_rad", "inlier_threshold_px",
                                      "min_inliers", "sigma_scale", "min_sigma_rad", "recover_keyframes") + [
            ("min_inlier_fraction", 0 <= self.min_inlier_fraction <= 1, "must be in [0, 1]"),
            ("min_parallax_px", self.min_parallax_px >= 0, "must be >= 0 px"),
            ("cauchy_px", self.cauchy_px is None or self.cauchy_px > 0, "must be > 0 or null (least squares)"),
            ("huber_k", self.huber_k is None or self.huber_k > 0, "must be > 0 or null (Gaussian)"),
            ("chi2_gate", self.chi2_gate is None or self.chi2_gate > 0, "must be > 0 or null (no gate)")])


@dataclass
class CameraFactorConfig:
    """KLT tracks of one camera on the graph's keyframe poses, while tracking is healthy: as translation directions
    between camera keyframes, or as smart projection factors."""

    camera: Literal["rgb", "thermal"] = "rgb"
    """Which camera's tracks (the sensor key ``rgb`` of ``--sensors`` switches the source on)."""
    factors: Literal["direction", "smart"] = "direction"
    """``direction``: one 2-dof translation-direction factor per camera keyframe pair (``direction`` below); ``smart``:
    the VIO's smart projection factors (the fields below ``direction``), more accurate with long tracks and several
    times the cost."""
    direction: DirectionFactorConfig = field(default_factory=DirectionFactorConfig)
    """The direction factors (``factors: direction``)."""
    keyframe_s: float = 0.2
    """Shortest spacing of the graph keyframes that get observations, s (the VIO's keyframe spacing). 0.4 cut the
    whole run on dev_lib_mis_40 (40 s, seed 9832, --sensors imu,thermal,foot,rgb, the shipped model) from 66.3 to
    47.7 s but raised ATE from 0.033 to 0.053 m."""
    stamp_tolerance_s: float = 1.0e-3
    """A graph keyframe gets observations only from a camera frame within this of its stamp, s."""
    max_landmarks: int = 100
    """Smart factors (re)built per camera keyframe, the longest tracks first: bounds the update. On a 40 s benign
    corridor walk (seed 9302) ATE 0.58 / 0.39 / 0.28 m at 20 / 40 / 100 for 56 / 57 / 83 ms CPU per keyframe
    (most of it the KLT front end). On dev_lib_mis_40 (above) 50 against 100: whole run 56.7 against 66.3 s, ATE
    0.036 against 0.033 m."""
    relinearize_position_threshold_m: float = 0.01
    """While this camera's factors are fused, the smoother relinearises positions at this threshold or below, m
    (``SmootherConfig.relinearize_position_threshold_m`` is 0.1 without a camera). Smart factors re-triangulate
    their landmarks at the poses' linearisation point: on dev_lib_mis_40 (above, ``--sensors
    imu,thermal,foot,rgb``) ATE 0.0391 m with positions and velocities at 0.1, 0.0345 m with positions at 0.01,
    0.0317 m with both at 0.01, for whole runs of 46.9 / 52.5 / 48.9 s."""
    relinearize_velocity_threshold_mps: float = 0.01
    """The same for velocities, m s^-1."""
    min_tracked: int = 15
    """Fewer features surviving from the previous camera keyframe marks the tracker lost."""
    recover_keyframes: int = 3
    """Consecutive healthy camera keyframes needed before the factors return."""
    frame_ransac_while_lost: bool = False
    """Run the front end's frame-to-frame essential-matrix RANSAC after a camera keyframe with too few tracks too.
    Off: it is skipped until the next good keyframe (no factor is added meanwhile, and the keyframe 2-point RANSAC,
    which judges recovery, still runs). On frames of noise (thick smoke, dev_smoke_40) that RANSAC took 13.6 of
    44.6 s under cProfile."""
    pixel_sigma: float = 5.0
    """Smart-factor pixel noise, px. The tracks of successive keyframes share their KLT errors, and 1 px made the
    fused state over-confident: on the five validation sequences of data/suite_v2 (every sensor + rgb, the shipped
    network; ``benchmarks/graph_consistency.py --sequences``), pose ANEES/6 4.93 / 6.32 / 2.09 / 4.26 / 0.69
    (hh_corridor_4, hh_library_5, rb_lab_train_9, rb_corridor_train_8, rb_office_train_6) and geometric-mean ATE
    0.063 m at 1 px; 0.044 m at 2, 0.043 m at 3, 0.039 m at 5 px (ANEES/6 0.52 / 0.84 / 0.34 / 0.88 / 0.34), 0.043 m
    at 8 and 0.046 m at 12 px. The lowest ATE of that grid, chosen by a rule set before the runs."""
    landmark_distance_threshold: float = 20.0
    """Smart-factor landmark distance limit, m."""
    outlier_threshold_frac: float = 8.0 / 752.0
    """Smart-factor dynamic outlier rejection threshold, fraction of the image width."""
    min_track_keyframes: int = 3
    """Keyframe observations before a track's smart factor enters the graph."""
    refresh_keyframes: int = 3
    """A growing track's factor is rebuilt after this many new observations, and once more when the track ends
    (``SmartFactorSettings``; 1: at every camera keyframe). Chosen by a rule set before the runs
    (``--sensors imu,thermal,foot,rgb``, the shipped model; the largest value within +5 % of 1's geometric-mean ATE
    with no walk 15 % worse) on validation hh_corridor_4 and hh_library_5 and development dev_lib_mis_40 and
    dev_smoke_40: ATE 0.0675 / 0.1949 / 0.0317 / 0.1308 m at 1, 0.0730 / 0.1916 / 0.0344 / 0.1308 m at 2,
    0.0698 / 0.1787 / 0.0325 / 0.1308 m at 3 (smoke: the tracker is lost throughout). Whole runs at 1 and 3:
    74.3 / 152.4 / 45.8 / 32.4 s and 87.3 / 93.5 / 31.6 / 32.7 s; smart factors built on hh_corridor_4 30,415 and
    17,120."""
    linearization: Linearization = "JACOBIAN_SVD"
    """Smart-factor linearisation. Not the VIO's HESSIAN: in this graph (network-rate keys, relative-pose and foot
    factors) HESSIAN factors made the smoother's linear system indeterminate, 9 window restarts on the validation
    walk hh_corridor_4 (ATE 0.185 m, 0.128 m without RGB); JACOBIAN_SVD: none, ATE 0.114 m."""

    def check(self, where: str) -> None:
        """Raise ``ConfigError`` naming the first field out of range."""
        require(self, where, positive(self, "keyframe_s", "max_landmarks", "pixel_sigma", "landmark_distance_threshold",
                                      "outlier_threshold_frac", "recover_keyframes", "refresh_keyframes") + [
            ("stamp_tolerance_s", self.stamp_tolerance_s >= 0, "must be >= 0 s"),
            ("relinearize_position_threshold_m", self.relinearize_position_threshold_m >= 0, "must be >= 0 m"),
            ("relinearize_velocity_threshold_mps", self.relinearize_velocity_threshold_mps >= 0,
             "must be >= 0 m s^-1"),
            ("min_tracked", self.min_tracked >= 0, "must be >= 0"),
            ("min_track_keyframes", self.min_track_keyframes >= 2, "must be >= 2 keyframes")])
