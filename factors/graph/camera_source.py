"""Camera tracks in the graph: the VIO front end's KLT tracks (``factors/vio_frontend.py``) as smart
projection factors on the keyframe poses (``factors/smart_tracks.py``, shared with ``factors/vio.py``), while the
tracker is healthy. A :class:`~hybrid_tio.factors.graph.step.ReplacingFactorSource`.

Time: every camera frame up to a keyframe's stamp is tracked; observations attach only to graph keyframes that
coincide with a camera frame (within ``stamp_tolerance_s``; the graph's keyframes are thermal-frame stamps, which
are the RGB stamps of the simulated rigs) and are at least ``keyframe_s`` after the previous camera keyframe.
Health: the VIO's rule (``LossMonitor``): a camera keyframe with fewer than ``min_tracked`` features surviving
from the previous one is lost; while lost, no factor is added and the factors of live tracks are removed (those
of frozen tracks, about to be marginalised, stay); ``recover_keyframes`` healthy keyframes bring them back.
Bound: at most ``max_landmarks`` factors are (re)built per camera keyframe. A restarted window (a cut or a
recovery) drops every track, whose factors went with the old window. After a camera keyframe with too few
tracks the front end skips its frame-to-frame RANSAC until the next good one (``frame_ransac_while_lost``); the
keyframe RANSAC still judges recovery, and the keyframes that bring the factors back had it on.
"""
from __future__ import annotations

import gtsam
import numpy as np

from hybrid_tio.core.errors import DataError
from hybrid_tio.core.events import RunEvent
from hybrid_tio.core.sensors import CameraSensor
from hybrid_tio.core.sequence import ImageStream, ImuData, Sequence
from hybrid_tio.factors.baseline_config import FrontendConfig
from hybrid_tio.factors.graph.camera_config import CameraFactorConfig
from hybrid_tio.factors.graph.direction_source import DirectionSource, camera_keyframe_stamps
from hybrid_tio.factors.graph.step import KeyframeStep
from hybrid_tio.factors.smart_tracks import SmartFactorSettings, SmartTracks
from hybrid_tio.factors.smoother import X
from hybrid_tio.factors.strapdown import gyro_rotation
from hybrid_tio.factors.vio import LossMonitor
from hybrid_tio.factors.vio_frontend import KltTracker, to_gray


class CameraSource:
    """Smart projection factors of one camera (see module doc). ``imu`` is the body IMU on the camera clock (the
    gyro's rotation between camera keyframes drives the front end's 2-point RANSAC)."""

    def __init__(self, stream: ImageStream, cam: CameraSensor, imu: ImuData, cfg: CameraFactorConfig,
                 frontend: FrontendConfig | None = None):
        self.stream, self.cam, self.imu, self.cfg = stream, cam, imu, cfg
        self.frontend = frontend or FrontendConfig()
        self.tracker = KltTracker(cam.K, self.frontend)
        settings = SmartFactorSettings(cfg.pixel_sigma, cfg.landmark_distance_threshold, cfg.outlier_threshold_frac,
                                       cfg.min_track_keyframes, cfg.linearization, cfg.refresh_keyframes)
        self.smart = SmartTracks(cam, settings, X, cfg.max_landmarks)
        self.events: list[RunEvent] = []
        self.monitor = LossMonitor(cfg.recover_keyframes, self.events)
        self.fused = 0
        """Smart factors added (each replacement counts)."""
        self.removed = 0
        """Smart factors removed (replaced, or dropped while lost)."""
        self.history: list[tuple[int, int, int]] = []
        """Per camera keyframe: (stamp ns, factors added, factors removed) of its successful update."""
        self._next = 0
        self._last_kf_ns: int | None = None
        self._window_start_ns: int | None = None
        self._remove: list[int] = []
        self._span = (0, 0)
        self._kf_pending = False

    @property
    def relinearize_caps(self) -> dict[str, float]:
        """Upper bounds on the smoother's position and velocity relinearisation thresholds (``step.FactorSource``)."""
        return {"relinearize_position_threshold_m": self.cfg.relinearize_position_threshold_m,
                "relinearize_velocity_threshold_mps": self.cfg.relinearize_velocity_threshold_mps}

    def keyframe_stamps(self) -> np.ndarray:
        """Camera frame stamps ``keyframe_s`` apart (ns): the graph's keyframes when no relative poses set them."""
        return camera_keyframe_stamps(self.stream.stamps_ns, self.cfg.keyframe_s, self.cam.rate_hz)

    def _frame_at(self, t_ns: int) -> int | None:
        """Track every frame up to ``t_ns``; the index of the one at ``t_ns`` (within tolerance), else None."""
        tol = int(self.cfg.stamp_tolerance_s * 1e9)
        stamps = self.stream.stamps_ns
        at = None
        while self._next < len(stamps) and int(stamps[self._next]) <= t_ns + tol:
            self.tracker.track(to_gray(self.stream.load(self._next), self.frontend))
            if abs(int(stamps[self._next]) - t_ns) <= tol:
                at = self._next
            self._next += 1
        return at

    def add_to(self, step: KeyframeStep, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> list[RunEvent]:
        """Observe the features at ``step.t_ns`` when it is a camera keyframe; add or drop smart factors."""
        self._remove, self._span, self._kf_pending = [], (graph.size(), graph.size()), False
        if step.window_start_ns != self._window_start_ns:  # a new window: the old factors are gone
            self._window_start_ns = step.window_start_ns
            self.smart.reset()
        if self._last_kf_ns is None:  # frames before the window's first key are not tracked
            while self._next < len(self.stream) and int(self.stream.stamps_ns[self._next]) < step.prev.t_ns:
                self._next += 1
        i = self._frame_at(step.t_ns)
        half_frame = int(0.5e9 / self.cam.rate_hz)
        if i is None or (self._last_kf_ns is not None
                         and step.t_ns - self._last_kf_ns < self.cfg.keyframe_s * 1e9 - half_frame):
            return self._drain()
        R_c0_c1 = None
        if self._last_kf_ns is not None:
            R_bc = self.cam.T_body_sensor[:3, :3]
            R_c0_c1 = R_bc.T @ gyro_rotation(self.imu, self._last_kf_ns, step.t_ns, step.prev.bias.gyroscope()) @ R_bc
        first = self._last_kf_ns is None
        self._last_kf_ns = step.t_ns
        ft = self.tracker.keyframe(R_c0_c1)
        self._kf_pending = True
        good = first or ft.tracked >= self.cfg.min_tracked
        healthy = self.monitor.step(step.t_ns, good, "few_features", tracked=int(ft.tracked), camera=self.cfg.camera)
        self.tracker.frame_ransac = good or self.cfg.frame_ransac_while_lost
        if not healthy:
            self._remove = self.smart.live_slots()
            self.smart.reset()
        else:
            def in_window(j: int) -> bool:
                return j == step.k or step.smoother.in_window(j, step.t_ns)

            self._remove = self.smart.observe(graph, step.k, ft.ids, ft.pts, in_window)
        self._span = (self._span[0], graph.size())
        return self._drain()

    def _drain(self) -> list[RunEvent]:
        out, self.events[:] = list(self.events), []
        return out

    def factors_to_remove(self) -> list[int]:
        """The replaced factors' slots (or, on losing track, every live track's)."""
        return self._remove

    def placed(self, new_factor_indices: list[int]) -> None:
        """Record the slots of the factors this step added."""
        a, b = self._span
        self.smart.placed(new_factor_indices[a:b])
        if self._last_kf_ns is not None and self._kf_pending:
            self.history.append((self._last_kf_ns, b - a, len(self._remove)))
        self.fused += b - a
        self.removed += len(self._remove)
        self._remove, self._span, self._kf_pending = [], (0, 0), False


def camera_source(seq: Sequence, imu: ImuData, cfg: CameraFactorConfig) -> CameraSource | DirectionSource:
    """The source of ``cfg.camera`` on ``seq`` (``imu``: the body IMU on the camera clock), by ``cfg.factors``: a
    :class:`DirectionSource` or a :class:`CameraSource`; a ``DataError`` naming the stream when the sequence lacks
    it."""
    stream, cam = getattr(seq, cfg.camera), getattr(seq.sensors, cfg.camera)
    if stream is None or cam is None:
        raise DataError(seq.root / cfg.camera / "data.csv",
                        f"graph camera factors need a {cfg.camera} stream and this sequence has none")
    kind = DirectionSource if cfg.factors == "direction" else CameraSource
    return kind(stream, cam, imu, cfg)
