"""The IMU across keyframe intervals: preintegration, short gaps bridged, long gaps cut.

Each gap is reported once (a cut gap may span several keyframe intervals). A keyframe inside a cut
gap has no IMU reaching it and is skipped; the first keyframe after it restarts the window from a
constant-velocity coast of the last state.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import gtsam
import numpy as np

from hybrid_tio.core.conventions import NS_PER_S, make_T, ns_to_s
from hybrid_tio.core.events import EventType, RunEvent, event
from hybrid_tio.core.sensors import ImuSensor
from hybrid_tio.core.sequence import ImuData
from hybrid_tio.factors.graph_config import GraphConfig
from hybrid_tio.factors.preintegration import LongImuGap, integrate_window, make_preintegration_params
from hybrid_tio.factors.smoother import KeyState


@dataclass
class ImuStep:
    """The IMU from the newest key to the next keyframe at ``t_ns``."""

    t_ns: int
    guess: KeyState | None
    """Predicted state at ``t_ns``; None when no IMU reaches it (inside a cut gap: the keyframe is skipped)."""
    pim: gtsam.PreintegratedCombinedMeasurements | None
    """The preintegrated interval; None when the chain was cut (``guess`` is then a constant-velocity coast)."""
    saturated: int = 0
    """Clipped samples in the interval."""
    coast_s: float = 0.0
    """Length of the coast after a cut, s."""
    events: list[RunEvent] = field(default_factory=list)

    @property
    def skipped(self) -> bool:
        """No IMU reaches this keyframe."""
        return self.guess is None

    @property
    def cut(self) -> bool:
        """The chain was cut before this keyframe: the window restarts here."""
        return self.guess is not None and self.pim is None


def window_kwargs(params: gtsam.PreintegrationCombinedParams, sensor: ImuSensor, cfg: GraphConfig) -> dict:
    """Keyword arguments of ``integrate_window`` for this sensor and config."""
    return dict(params=params, rate_hz=sensor.rate_hz, gap_factor=cfg.imu.gap_factor, max_gap_s=cfg.imu.max_gap_s,
                gap_noise_scale=cfg.imu.gap_noise_scale, saturation=(sensor.saturation_gyro, sensor.saturation_accel),
                saturation_noise_scale=cfg.imu.saturation_noise_scale)


def preintegration_params(sensor: ImuSensor, cfg: GraphConfig) -> gtsam.PreintegrationCombinedParams:
    """GTSAM preintegration parameters of ``sensor`` under ``cfg.imu``."""
    return make_preintegration_params(sensor, integration_sigma=cfg.imu.integration_sigma,
                                      noise_scale=cfg.imu.noise_scale)


class ImuPropagator:
    """Preintegrates the IMU (on the camera time axis) between keyframes, reporting each gap once."""

    def __init__(self, imu: ImuData, sensor: ImuSensor, cfg: GraphConfig):
        self.imu = imu
        self.params = preintegration_params(sensor, cfg)
        self._kw = window_kwargs(self.params, sensor, cfg)
        self._reported: set[tuple[str, int]] = set()

    def step(self, prev: KeyState, t_ns: int) -> ImuStep:
        """Propagate ``prev`` to ``t_ns`` (see :class:`ImuStep` for the three outcomes)."""
        pim = gtsam.PreintegratedCombinedMeasurements(self.params, prev.bias)
        try:
            rep = integrate_window(pim, self.imu, prev.t_ns, t_ns, **self._kw)
        except LongImuGap as gap:
            return self._cut(prev, t_ns, gap)
        out = ImuStep(t_ns, None, pim, saturated=rep.saturated)
        if rep.saturated:
            out.events.append(event(EventType.IMU_SATURATED, ns_to_s(prev.t_ns), ns_to_s(t_ns), samples=rep.saturated))
        for a, b in rep.bridged:
            if self._first(("bridge", a)):
                out.events.append(event(EventType.IMU_GAP_BRIDGED, ns_to_s(a), ns_to_s(b)))
        nav = pim.predict(prev.nav, prev.bias)
        out.guess = KeyState(t_ns, nav.pose().matrix(), np.asarray(nav.velocity()), prev.bias)
        return out

    def _cut(self, prev: KeyState, t_ns: int, gap: LongImuGap) -> ImuStep:
        out = ImuStep(t_ns, None, None)
        if self._first(("cut", gap.t_before_ns)):
            out.events.append(event(EventType.IMU_GAP_CUT, ns_to_s(gap.t_before_ns), ns_to_s(gap.t_after_ns), str(gap)))
        if t_ns >= gap.t_after_ns:
            out.coast_s = (t_ns - prev.t_ns) / NS_PER_S
            position = prev.pose[:3, 3] + prev.vel * out.coast_s
            out.guess = KeyState(t_ns, make_T(prev.pose[:3, :3], position), prev.vel.copy(), prev.bias)
        return out

    def _first(self, key: tuple[str, int]) -> bool:
        """True the first time a gap is seen."""
        if key in self._reported:
            return False
        self._reported.add(key)
        return True


def imu_rate_poses(states: list[KeyState], imu: ImuData, sensor: ImuSensor,
                   cfg: GraphConfig) -> tuple[np.ndarray, np.ndarray]:
    """Poses at every IMU stamp between consecutive keyframes, propagated from the earlier keyframe's
    smoothed state and bias (the same preintegration as the factors). Intervals the IMU cannot cross
    (long gaps) are left out. Returns (stamps_ns (M,), poses (M, 4, 4)), keyframes included."""
    params = preintegration_params(sensor, cfg)
    kw = window_kwargs(params, sensor, cfg)
    stamps, poses = [states[0].t_ns], [states[0].pose]
    for a, b in itertools.pairwise(states):
        inner = imu.stamps_ns[(imu.stamps_ns > a.t_ns) & (imu.stamps_ns < b.t_ns)]
        pim = gtsam.PreintegratedCombinedMeasurements(params, a.bias)
        prev = a.t_ns
        try:
            for t in inner:
                integrate_window(pim, imu, prev, int(t), **kw)
                prev = int(t)
                stamps.append(int(t))
                poses.append(pim.predict(a.nav, a.bias).pose().matrix())
        except LongImuGap:
            pass
        stamps.append(b.t_ns)
        poses.append(b.pose)
    return np.array(stamps, dtype=np.int64), np.array(poses)
