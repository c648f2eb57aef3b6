"""Camera translation directions in the graph: one 2-dof factor (``factors/direction_factor.py``) between
consecutive camera keyframes while the camera tracks. A :class:`~hybrid_tio.factors.graph.step.FactorSource`.

Time: a graph keyframe is measured against the camera keyframe when it coincides with a camera frame (within
``camera.stamp_tolerance_s``) ``direction.keyframe_s`` after it, or earlier once the gyro has turned
``direction.max_rotation_rad``, and becomes the next camera keyframe unless the pair lacks parallax (then the
camera keyframe is held, up to ``direction.max_keyframe_s``); only those frames are decoded and tracked
(``factors/direction_frontend.py``'s ``KeyframeDirections``), with the gyro's rotation between them (the body IMU
on the camera clock, bias from the window's estimate). A chain of keyframes restarts when the camera keyframe has
left the window (or the window itself restarted).
Health: a pair without enough agreeing tracks is lost (``LossMonitor``, the VIO's); measurements return after
``recover_keyframes`` healthy pairs. A pair still without parallax at ``max_keyframe_s`` adds nothing and is not a
loss.
Gate: a measurement whose squared Mahalanobis distance to the direction predicted from the window (key ``c0``'s
estimate and the IMU's guess of the new key) exceeds ``chi2_gate`` is rejected, the distance taken against the
measurement's covariance plus the prediction's (``sources.prediction_covariance``, asked for only when the
measurement's alone would reject); one pointing away from the prediction (``u . d < 0``) is always rejected.
"""
from __future__ import annotations

import gtsam
import numpy as np

from hybrid_tio.core.conventions import ns_to_s, relative_pose
from hybrid_tio.core.events import EventType, RunEvent, event
from hybrid_tio.core.sensors import CameraSensor
from hybrid_tio.core.sequence import ImageStream, ImuData
from hybrid_tio.factors.baseline_config import FrontendConfig
from hybrid_tio.factors.direction_factor import direction_error, direction_factor, tangent_basis
from hybrid_tio.factors.direction_frontend import DirectionMeasurement, KeyframeDirections
from hybrid_tio.factors.graph.camera_config import CameraFactorConfig
from hybrid_tio.factors.graph.sources import prediction_covariance
from hybrid_tio.factors.graph.step import KeyframeStep
from hybrid_tio.factors.smoother import X
from hybrid_tio.factors.strapdown import gyro_rotation
from hybrid_tio.factors.vio import LossMonitor
from hybrid_tio.factors.vio_frontend import to_gray


def camera_keyframe_stamps(stamps_ns: np.ndarray, spacing_s: float, rate_hz: float) -> np.ndarray:
    """Camera frame stamps (ns) at least ``spacing_s`` apart (less half a frame at ``rate_hz``), from the first."""
    out: list[int] = []
    half_frame = int(0.5e9 / rate_hz)
    for t in np.asarray(stamps_ns).tolist():
        if not out or t - out[-1] >= spacing_s * 1e9 - half_frame:
            out.append(int(t))
    return np.array(out, np.int64)


def direction_mahalanobis(m: DirectionMeasurement, T_pred: np.ndarray, T_body_cam: np.ndarray,
                          pred_cov: np.ndarray | None = None) -> tuple[float, float]:
    """Squared Mahalanobis distance of measurement ``m`` at the predicted body relative pose ``T_pred`` (T_0_1),
    against ``m.cov`` plus the prediction's covariance ``pred_cov`` (6x6, right tangent at ``T_pred``, GTSAM order)
    mapped through the direction's Jacobian; and ``u . d``, the cosine between prediction and measurement (the
    error's norm is their angle)."""
    e, _, J = direction_error(np.eye(4), T_pred, T_body_cam, tangent_basis(m.d))
    S = m.cov + (J @ pred_cov @ J.T if pred_cov is not None else 0.0)
    return float(e @ np.linalg.solve(S, e)), float(np.cos(np.linalg.norm(e)))


class DirectionSource:
    """Translation-direction factors of one camera (see module doc)."""

    def __init__(self, stream: ImageStream, cam: CameraSensor, imu: ImuData, cfg: CameraFactorConfig,
                 frontend: FrontendConfig | None = None):
        self.stream, self.cam, self.imu, self.cfg = stream, cam, imu, cfg
        self.frontend = frontend or FrontendConfig()
        self.directions = KeyframeDirections(cam.K, self.frontend, cfg.direction, cam.rate_hz)
        self.events: list[RunEvent] = []
        self.monitor = LossMonitor(cfg.direction.recover_keyframes, self.events)
        self.fused = 0
        """Direction factors added."""
        self.history: list[tuple[int, DirectionMeasurement, bool]] = []
        """Per camera keyframe pair: (stamp of the later keyframe, ns; its measurement; whether it was fused)."""
        self._last: tuple[int, int] | None = None  # (key, stamp ns) of the previous camera keyframe
        self._window_start_ns: int | None = None

    def keyframe_stamps(self) -> np.ndarray:
        """Camera frame stamps ``direction.keyframe_s`` apart (ns): the graph's keyframes when no relative poses set
        them."""
        return camera_keyframe_stamps(self.stream.stamps_ns, self.cfg.direction.keyframe_s, self.cam.rate_hz)

    def _frame_at(self, t_ns: int) -> int | None:
        """Index of the camera frame at ``t_ns`` (within tolerance), else None."""
        if not len(self.stream):
            return None
        i = self.stream.index_at(t_ns)
        return i if abs(int(self.stream.stamps_ns[i]) - t_ns) <= self.cfg.stamp_tolerance_s * 1e9 else None

    def add_to(self, step: KeyframeStep, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> list[RunEvent]:
        """Track and measure when ``step`` is a camera keyframe; add its direction factor when healthy and gated in."""
        dcfg = self.cfg.direction
        if step.window_start_ns != self._window_start_ns or (
                self._last is not None and not step.smoother.in_window(self._last[0], step.t_ns)):
            self._window_start_ns, self._last = step.window_start_ns, None
            self.directions.reset()
        i = self._frame_at(step.t_ns)
        if i is None:
            return self._drain()
        R_c0_c1 = np.eye(3)
        if self._last is not None:
            R_bc = self.cam.T_body_sensor[:3, :3]
            R_c0_c1 = R_bc.T @ gyro_rotation(self.imu, self._last[1], step.t_ns, step.prev.bias.gyroscope()) @ R_bc
        previous = self._last
        m = self.directions.offer(step.t_ns, lambda: to_gray(self.stream.load(i), self.frontend), R_c0_c1)
        if self.directions.keyframe_ns == step.t_ns:
            self._last = (step.k, step.t_ns)
        if m is None or previous is None:
            return self._drain()
        k0, t0 = previous
        healthy = self.monitor.step(step.t_ns, m.tracking, m.problem or "", tracked=m.tracked, inliers=m.inliers,
                                    camera=self.cfg.camera)
        fuse = healthy and m.d is not None and not step.saturated and self._gate(m, k0, t0, step)
        self.history.append((step.t_ns, m, fuse))
        if fuse:
            graph.add(direction_factor(X(k0), X(step.k), m.d, m.cov, self.cam.T_body_sensor, dcfg.huber_k))
            self.fused += 1
        return self._drain()

    def _gate(self, m: DirectionMeasurement, k0: int, t0: int, step: KeyframeStep) -> bool:
        """Whether ``m`` agrees with the window's prediction (module doc); a rejection is an event."""
        T_pred = relative_pose(step.smoother.current[k0].pose, step.guess.pose)
        d2, cos = direction_mahalanobis(m, T_pred, self.cam.T_body_sensor)
        gate = self.cfg.direction.chi2_gate
        if gate is not None and d2 > gate and cos > 0:
            cov = prediction_covariance(step, k0)
            if cov is not None:
                d2, cos = direction_mahalanobis(m, T_pred, self.cam.T_body_sensor, cov)
        if cos <= 0 or (gate is not None and d2 > gate):
            self.events.append(event(EventType.VISION_REJECTED, ns_to_s(t0), ns_to_s(step.t_ns), chi2=d2,
                                     cos=cos, camera=self.cfg.camera))
            return False
        return True

    def _drain(self) -> list[RunEvent]:
        out, self.events[:] = list(self.events), []
        return out

