"""Classical monocular VIO on GTSAM, the Kimera-VIO recipe (``run --mode vio [--camera rgb|thermal]``).

Keyframes every ``keyframe_s`` carry ``X`` (Pose3 ``T_world_body``), ``V`` (m s^-1, world) and ``B``
(``imuBias.ConstantBias``), linked by ``CombinedImuFactor`` (gap-aware preintegration from
``factors.preintegration``). Each KLT track with at least ``min_track_keyframes`` keyframe
observations is one ``SmartProjectionPoseFactorCal3_S2`` (``body_P_sensor`` = the camera's
``T_body_sensor``; HESSIAN, ZERO_ON_DEGENERACY, landmark distance and outlier limits). A track
that gains an observation gets a new factor and its old one is removed through ``factorsToRemove``;
a track is frozen once its first keyframe nears the end of the window, so that no update removes
or references a factor or key the smoother has marginalised. Still keyframe intervals (body IMU)
get Kimera's zero-velocity and no-motion factors. Everything runs in an
``IncrementalFixedLagSmoother`` of ``horizon_s``.

Outliers: frame-to-frame KLT with a forward-backward check and 5-point essential-matrix RANSAC,
then at each keyframe a 2-point translation RANSAC against the previous keyframe with the gyro's
rotation (Kimera's mono option), then the smart factors' own outlier rejection.

Honest failure: a keyframe with fewer than ``min_tracked`` features surviving from the previous
keyframe is *lost*, and so is one whose vision update makes the newest IMU factors inconsistent
(``imu_consistency_max``: the update is rolled back and the window restarts from the IMU
prediction). While lost the estimator carries on with the IMU (and standstill) factors only and
returns to ``ok`` after ``recover_keyframes`` good keyframes. Any GTSAM exception restarts the
window from the last estimate (event ``recovery``). Lost intervals go to
``Trajectory.lost`` and events; the run's status is ``lost`` when there was any. The output has
one pose per keyframe, each the last (fixed-lag smoothed) estimate it had in the window. The
world frame is the start's gravity-aligned body frame (yaw 0, origin at the first keyframe).
"""
from __future__ import annotations

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, V, X

from hybrid_tio.core.config_tree import with_overrides
from hybrid_tio.core.conventions import ns_to_s
from hybrid_tio.core.errors import ConfigError, DataError, EstimationError
from hybrid_tio.core.estimator import EstimatorOutput, RunOptions
from hybrid_tio.core.events import EventType, RunEvent, event
from hybrid_tio.core.sensors import CameraSensor
from hybrid_tio.core.sequence import ImageStream, Sequence
from hybrid_tio.core.trajectory import Trajectory
from hybrid_tio.factors.baseline_config import VioConfig
from hybrid_tio.factors.clock import on_camera_clock
from hybrid_tio.factors.preintegration import LongImuGap, bias_prior_noise, integrate_window, make_preintegration_params
from hybrid_tio.factors.smart_tracks import SmartFactorSettings, SmartTracks
from hybrid_tio.factors.standstill import imu_still_mask, standstill_factors, still_intervals
from hybrid_tio.factors.strapdown import gyro_rotation, saturation_events, static_init, static_init_event
from hybrid_tio.factors.vio_frontend import KltTracker, to_gray

RELINEARIZE_THRESHOLD = 0.01
"""ISAM2 relinearisation threshold (tangent units), relinearising every update."""
RESTART_POSE_SIGMA = 0.01
"""Prior sigma (rad, m) on the pose a restarted window starts from."""
LOST_GAP_POSE_SIGMA = 1.0
"""Sigma of the weak pose link (rad, m) bridging an IMU gap too long to preintegrate."""


def select_camera(seq: Sequence, camera: str) -> tuple[ImageStream, CameraSensor]:
    """The image stream and its description for ``--camera``; a clear error when it is missing."""
    if camera not in ("rgb", "thermal"):
        raise ConfigError(f"camera must be 'rgb' or 'thermal', got {camera!r}")
    stream, cam = getattr(seq, camera), getattr(seq.sensors, camera)
    if stream is None or cam is None:
        raise DataError(seq.root / camera / "data.csv",
                        f"vio --camera {camera} needs a {camera} stream and this sequence has none")
    return stream, cam


def smart_settings(cfg: VioConfig) -> SmartFactorSettings:
    """The smart-factor fields of the VIO config."""
    return SmartFactorSettings(cfg.pixel_sigma, cfg.landmark_distance_threshold, cfg.outlier_threshold_frac,
                               cfg.min_track_keyframes)


class VioBackend:
    """Keyframe graph in a fixed-lag smoother (see module doc)."""

    def __init__(self, seq: Sequence, cam: CameraSensor, cfg: VioConfig):
        self.seq, self.cfg = seq, cfg
        self.params = make_preintegration_params(seq.sensors.imu, integration_sigma=cfg.integration_sigma)
        self.smart = SmartTracks(cam, smart_settings(cfg), X)
        self.smoother = self._new_smoother()
        self.kf_ns: list[int] = []
        self.poses: dict[int, np.ndarray] = {}
        self.state: gtsam.NavState | None = None
        self.bias = gtsam.imuBias.ConstantBias()
        self.still_mask = imu_still_mask(seq.imu, seq.sensors.imu, cfg.standstill)
        self.events: list[RunEvent] = []
        self.imu_factors: dict[int, gtsam.CombinedImuFactor] = {}

    def _new_smoother(self) -> gtsam.IncrementalFixedLagSmoother:
        isam = gtsam.ISAM2Params()
        isam.setRelinearizeThreshold(RELINEARIZE_THRESHOLD)
        isam.relinearizeSkip = 1
        return gtsam.IncrementalFixedLagSmoother(self.cfg.horizon_s, isam)

    def _restart(self, k: int, t_ns: int, error: str) -> None:
        """A fresh window at key ``k`` from ``self.state``/``self.bias`` (after a GTSAM exception or a
        rejected update): a tight pose prior, the usual velocity prior and a tight bias prior."""
        self.events.append(event(EventType.RECOVERY, ns_to_s(t_ns), message=" ".join(error.split())[:160]))
        self.smoother = self._new_smoother()
        self.smart.reset()
        c = self.cfg
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        iso = gtsam.noiseModel.Isotropic.Sigma
        graph.add(gtsam.PriorFactorPose3(X(k), self.state.pose(), iso(6, RESTART_POSE_SIGMA)))
        graph.add(gtsam.PriorFactorVector(V(k), self.state.velocity(), iso(3, c.prior_sigma_velocity)))
        bias_noise = bias_prior_noise(c.restart_sigma_accel_bias, c.restart_sigma_gyro_bias)
        graph.add(gtsam.PriorFactorConstantBias(B(k), self.bias, bias_noise))
        values.insert(X(k), self.state.pose())
        values.insert(V(k), self.state.velocity())
        values.insert(B(k), self.bias)
        try:
            self._update(graph, values, {X(k): ns_to_s(t_ns), V(k): ns_to_s(t_ns), B(k): ns_to_s(t_ns)}, [])
        except RuntimeError as exc:  # a prior-only window does not fail; if it does, the run cannot go on
            raise EstimationError(f"vio: the window could not be restarted at t={ns_to_s(t_ns):.3f} s: {exc}") from exc

    def _update(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, stamps: dict[int, float],
                remove: list[int]) -> None:
        self.smoother.update(graph, values, stamps, remove)

    def _in_window(self, k: int, now_ns: int, margin_kf: float = 2.0) -> bool:
        return (self.kf_ns[k] - now_ns) * 1e-9 > -(self.cfg.horizon_s - margin_kf * self.cfg.keyframe_s)

    def add_keyframe(self, t_ns: int, ids: np.ndarray, pts: np.ndarray, use_vision: bool, R0: np.ndarray | None = None,
                     bg0: np.ndarray | None = None) -> bool:
        """Add keyframe ``k`` at ``t_ns`` with its features; vision factors only when ``use_vision``.

        Returns False when the update with vision was rejected as inconsistent with the IMU."""
        k = len(self.kf_ns)
        self.kf_ns.append(int(t_ns))
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        c = self.cfg
        if k == 0:
            self._first_key(graph, R0, bg0)
        else:
            self._imu_link(graph, k, t_ns)
        values.insert(X(k), self.state.pose())
        values.insert(V(k), self.state.velocity())
        values.insert(B(k), self.bias)
        remove = self.smart.observe(graph, k, ids, pts, lambda j: self._in_window(j, t_ns)) if use_vision else []
        stamps = {X(k): ns_to_s(t_ns), V(k): ns_to_s(t_ns), B(k): ns_to_s(t_ns)}
        predicted, bias_before = self.state, self.bias
        try:
            self._update(graph, values, stamps, remove)
        except RuntimeError as exc:  # GTSAM's IndeterminantLinearSystem and kin: restart, never crash
            self._restart(k, t_ns, str(exc))
        n_new = self.smart.pending()  # 0 after a restart
        est = self.smoother.calculateEstimate()
        if n_new and self._imu_error(k, est) > c.imu_consistency_max:
            self.events.append(event(EventType.VISION_REJECTED, ns_to_s(t_ns), imu_error=self._imu_error(k, est)))
            self.state, self.bias = predicted, bias_before
            self._restart(k, t_ns, "vision inconsistent with the IMU")
            self._record(k)
            return False
        if n_new:
            new_idx = list(self.smoother.getISAM2Result().getNewFactorsIndices())
            self.smart.placed(new_idx[graph.size() - n_new:graph.size()])
        self._record(k)
        return True

    def _first_key(self, graph: gtsam.NonlinearFactorGraph, R0: np.ndarray, bg0: np.ndarray) -> None:
        """State and priors of key 0: attitude ``R0`` (world from body), at rest, gyro bias ``bg0``."""
        c = self.cfg
        pose = gtsam.Pose3(gtsam.Rot3(R0), np.zeros(3))
        self.bias = gtsam.imuBias.ConstantBias(np.zeros(3), bg0)
        self.state = gtsam.NavState(pose, np.zeros(3))
        graph.add(gtsam.PriorFactorPose3(X(0), pose, gtsam.noiseModel.Isotropic.Sigma(6, c.prior_sigma_pose)))
        v_noise = gtsam.noiseModel.Isotropic.Sigma(3, c.prior_sigma_velocity)
        graph.add(gtsam.PriorFactorVector(V(0), np.zeros(3), v_noise))
        bias_noise = bias_prior_noise(c.prior_sigma_accel_bias, c.prior_sigma_gyro_bias)
        graph.add(gtsam.PriorFactorConstantBias(B(0), self.bias, bias_noise))

    def _imu_link(self, graph: gtsam.NonlinearFactorGraph, k: int, t_ns: int) -> None:
        """Join key ``k`` to key ``k-1``: the IMU factor (and the IMU prediction as ``self.state``), or across
        a gap too long to preintegrate a weak pose link; standstill factors on a still interval."""
        c = self.cfg
        pim = gtsam.PreintegratedCombinedMeasurements(self.params, self.bias)
        try:
            integrate_window(pim, self.seq.imu, self.kf_ns[k - 1], t_ns, params=self.params,
                             rate_hz=self.seq.sensors.imu.rate_hz)
            imu_factor = gtsam.CombinedImuFactor(X(k - 1), V(k - 1), X(k), V(k), B(k - 1), B(k), pim)
            graph.add(imu_factor)
            self.imu_factors[k] = imu_factor
            self.state = pim.predict(self.state, self.bias)
        except LongImuGap as gap:
            span = (ns_to_s(gap.t_before_ns), ns_to_s(gap.t_after_ns))
            self.events.append(event(EventType.IMU_GAP_CUT, *span, str(gap)))
            weak = gtsam.noiseModel.Isotropic.Sigma(6, LOST_GAP_POSE_SIGMA)
            graph.add(gtsam.BetweenFactorPose3(X(k - 1), X(k), gtsam.Pose3(), weak))
            graph.add(gtsam.PriorFactorVector(V(k), np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(3, 1.0)))
            graph.add(gtsam.BetweenFactorConstantBias(B(k - 1), B(k), gtsam.imuBias.ConstantBias(),
                                                      bias_prior_noise(0.1, 0.01)))
        edges = np.array(self.kf_ns[-2:], np.int64)
        if c.standstill.enabled and still_intervals(edges, self.seq.imu, self.still_mask, c.standstill)[0]:
            for f in standstill_factors(X(k - 1), X(k), V(k), c.standstill):
                graph.add(f)

    def _imu_error(self, k: int, est: gtsam.Values) -> float:
        """Largest error of the newest ``consistency_keyframes`` IMU factors still in the window."""
        errs = [self.imu_factors[j].error(est) for j in range(max(1, k - self.cfg.consistency_keyframes + 1), k + 1)
                if j in self.imu_factors and est.exists(X(j - 1)) and est.exists(X(j))]
        return max(errs, default=0.0)

    def _record(self, k: int) -> None:
        """Keep the window's estimates (a key's last one is its fixed-lag smoothed output)."""
        c = self.cfg
        est = self.smoother.calculateEstimate()
        for i in range(max(0, k - int(c.horizon_s / c.keyframe_s) - 2), k + 1):
            if est.exists(X(i)):
                self.poses[i] = est.atPose3(X(i)).matrix()
        self.bias = est.atConstantBias(B(k))
        self.state = gtsam.NavState(est.atPose3(X(k)), est.atVector(V(k)))
        for j in [j for j in self.imu_factors if not est.exists(X(j - 1))]:
            del self.imu_factors[j]


class LossMonitor:
    """The ok/lost state machine: lost at the first bad keyframe, ok again after ``recover`` good ones."""

    def __init__(self, recover: int, events: list[RunEvent]):
        self.recover, self.events = recover, events
        self.lost: list[tuple[float, float]] = []
        self.since: int | None = None
        self.good_run = 0

    def step(self, t_ns: int, good: bool, reason: str, **extra) -> bool:
        """Record keyframe ``t_ns`` as good or bad; returns whether vision may be used now."""
        if not good:
            self.good_run = 0
            if self.since is None:
                self.since = t_ns
                self.events.append(event(EventType.LOST, ns_to_s(t_ns), reason=reason, **extra))
        elif self.since is not None:
            self.good_run += 1
            if self.good_run >= self.recover:
                self.lost.append((ns_to_s(self.since), ns_to_s(t_ns)))
                self.events.append(event(EventType.RECOVERED, ns_to_s(t_ns), **extra))
                self.since = None
        return self.since is None

    def close(self, t_end_ns: int) -> list[tuple[float, float]]:
        """Close an open lost interval at ``t_end_ns``; returns all lost intervals (s)."""
        if self.since is not None:
            self.lost.append((ns_to_s(self.since), ns_to_s(t_end_ns)))
            self.events.append(event(EventType.LOST_UNTIL_END, ns_to_s(self.since)))
            self.since = None
        return self.lost


def estimate_vio(seq: Sequence, opts: RunOptions) -> EstimatorOutput:
    """Monocular KLT + smart-factor VIO with IMU preintegration (see module doc)."""
    cfg = with_overrides(VioConfig(), opts.params)
    stream, cam = select_camera(seq, opts.camera)
    clock = on_camera_clock(seq, cfg.clock)
    seq = clock.seq
    init = static_init(seq.imu, seq.sensors.imu, cfg.init, str(seq.root / "imu" / "data.csv"))
    t_start = int(seq.imu.stamps_ns[init.index])
    t_end = int(seq.imu.stamps_ns[-1])
    frames = [i for i, t in enumerate(stream.stamps_ns) if t_start <= t <= t_end]
    if len(frames) < 2:
        raise DataError(stream.folder / "data.csv",
                        "fewer than 2 frames inside the IMU's time span after initialisation")
    tracker = KltTracker(cam.K, cfg.frontend)
    backend = VioBackend(seq, cam, cfg)
    events = saturation_events(seq.imu, seq.sensors.imu, "imu")
    events += [static_init_event(init, seq.imu), clock.event]
    monitor = LossMonitor(cfg.recover_keyframes, events)
    R_bc = cam.T_body_sensor[:3, :3]
    last_kf: int | None = None
    half_frame = int(0.5e9 / cam.rate_hz)
    tracked_counts = []
    for i in frames:
        t = int(stream.stamps_ns[i])
        tracker.track(to_gray(stream.load(i), cfg.frontend))
        if last_kf is not None and t - last_kf < cfg.keyframe_s * 1e9 - half_frame:
            continue
        R_c0_c1 = None
        if last_kf is not None:
            R_b = gyro_rotation(seq.imu, last_kf, t, backend.bias.gyroscope())
            R_c0_c1 = R_bc.T @ R_b @ R_bc
        ft = tracker.keyframe(R_c0_c1)
        first = last_kf is None
        last_kf = t
        tracked_counts.append(ft.tracked)
        use_vision = monitor.step(t, first or ft.tracked >= cfg.min_tracked, "few_features", tracked=int(ft.tracked))
        if not backend.add_keyframe(t, ft.ids, ft.pts, use_vision, init.R, init.gyro_bias):
            monitor.step(t, False, "vision_rejected")
    lost = monitor.close(backend.kf_ns[-1])
    events.extend(backend.events)
    ks = sorted(backend.poses)
    stamps = ns_to_s(np.array([backend.kf_ns[k] for k in ks], np.int64))
    traj = Trajectory(stamps, np.stack([backend.poses[k] for k in ks]), lost=lost)
    info = {"estimator": "kimera_like_vio", "camera": opts.camera, "keyframes": len(ks),
            "median_tracked": float(np.median(tracked_counts)) if tracked_counts else 0.0,
            "lost_s": float(sum(b - a for a, b in lost)), **clock.info()}
    return EstimatorOutput(traj, "lost" if lost else "ok", events, info=info, config=cfg)
