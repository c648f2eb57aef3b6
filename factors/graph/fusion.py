"""The sliding-window fusion loop: keyframes, the initial state, and one step per keyframe (IMU
propagation, the factor sources, the smoother update, recovery).

Time axis: the camera's. Keyframes are the measurements' end points; stretches without measurements
get IMU-only keyframes.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import gtsam
import numpy as np

from hybrid_tio.core.conventions import NS_PER_S, gravity_aligned_rotation, make_T, ns_to_s
from hybrid_tio.core.errors import EstimationError
from hybrid_tio.core.events import EventType, RunEvent, event
from hybrid_tio.core.relpose import RelativePose
from hybrid_tio.core.sensors import ImuSensor, WheelSensor
from hybrid_tio.core.sequence import ImuData, WheelData
from hybrid_tio.factors.graph.propagation import ImuPropagator
from hybrid_tio.factors.graph.recovery import cut_priors, recover, restart
from hybrid_tio.factors.graph.sources import RelPoseSource, StandstillSource
from hybrid_tio.factors.graph.step import FactorSource, KeyframeStep, ReplacingFactorSource
from hybrid_tio.factors.graph_config import GraphConfig, PriorConfig, SmootherConfig
from hybrid_tio.factors.smoother import B, KeyframeSmoother, KeyState, V, X, state_values
from hybrid_tio.factors.standstill import imu_still_mask, runs_of, still_intervals


@dataclass
class FusionResult:
    """Smoothed keyframe states, events, per-update timings (s) and the count of fused measurements."""

    states: list[KeyState]
    events: list[RunEvent] = field(default_factory=list)
    update_s: list[float] = field(default_factory=list)
    """Wall time of each keyframe step: preintegration, factor construction, smoother update, marginals."""
    update_cpu_s: list[float] = field(default_factory=list)
    """Process CPU time of each keyframe step (insensitive to other load on the machine)."""
    relposes_fused: int = 0
    """Relative-pose factors that entered the graph (not gated, not skipped)."""


def keyframe_times(meas: list[RelativePose], imu: ImuData, cfg: GraphConfig,
                   extra_ns: np.ndarray | None = None) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Keyframe stamps (ns) inside the IMU's span (the measurements' end points and ``extra_ns``) and the
    stretches without either, filled by IMU-only keys."""
    lo, hi = int(imu.stamps_ns[0]), int(imu.stamps_ns[-1])
    ends = np.array([t for m in meas for t in (m.t0_ns, m.t1_ns)], dtype=np.int64)
    ends = np.unique(np.concatenate([ends, np.asarray(extra_ns if extra_ns is not None else [], np.int64)]))
    ends = ends[(ends >= lo) & (ends <= hi)]
    period = int(cfg.smoother.imu_only_period_s * NS_PER_S)
    if len(ends) == 0:
        return np.arange(lo, hi + 1, period, dtype=np.int64), [(lo, hi)]
    gaps = np.flatnonzero(np.diff(ends) > cfg.smoother.max_keyframe_gap_s * NS_PER_S)
    fill = [np.arange(ends[g] + period, ends[g + 1] - period // 2, period, dtype=np.int64) for g in gaps]
    return np.unique(np.concatenate([ends, *fill])), [(int(ends[g]), int(ends[g + 1])) for g in gaps]


def initial_state(imu: ImuData, still: np.ndarray, t0_ns: int,
                  cfg: PriorConfig) -> tuple[KeyState, np.ndarray, np.ndarray, np.ndarray, bool]:
    """State and prior covariances at the first keyframe: roll and pitch from the first accelerometer
    window (yaw 0, position 0), gyro bias from its mean when the window is stationary, with that mean's standard
    error (sample std / sqrt(n) per axis) as its prior sigma when ``cfg.gyro_bias_from_still_start``."""
    i0 = int(np.searchsorted(imu.stamps_ns, t0_ns))
    i1 = max(int(np.searchsorted(imu.stamps_ns, t0_ns + int(cfg.init_window_s * NS_PER_S), side="right")), i0 + 2)
    acc, gyr, st = imu.accel[i0:i1], imu.gyro[i0:i1], still[i0:i1]
    static = bool(len(st) and st.all())
    R0 = gravity_aligned_rotation(acc.mean(axis=0))
    bias = gtsam.imuBias.ConstantBias(np.zeros(3), gyr.mean(axis=0) if static else np.zeros(3))
    rp = cfg.rot_sigma_rad if static else cfg.rot_sigma_moving_rad
    W = np.diag([rp**2, rp**2, cfg.yaw_sigma_rad**2])  # world-frame attitude
    pose_cov = np.zeros((6, 6))
    pose_cov[:3, :3] = R0.T @ W @ R0  # GTSAM's rotation tangent is body-frame
    pose_cov[3:, 3:] = np.eye(3) * cfg.pos_sigma_m**2
    v_sig = cfg.vel_sigma_static_mps if static else cfg.vel_sigma_mps
    gyro_var = np.full(3, cfg.gyro_bias_sigma**2)
    if static and cfg.gyro_bias_from_still_start:
        gyro_var = gyr.var(axis=0, ddof=1) / len(gyr)
    bias_cov = np.diag(np.r_[np.full(3, cfg.accel_bias_sigma**2), gyro_var])
    state = KeyState(int(t0_ns), make_T(R0, np.zeros(3)), np.zeros(3), bias)
    return state, pose_cov, np.eye(3) * v_sig**2, bias_cov, static


def _span_s(imu: ImuData) -> float:
    return (int(imu.stamps_ns[-1]) - int(imu.stamps_ns[0])) / NS_PER_S if len(imu) else 0.0


def smoother_config(cfg: SmootherConfig, sources: list[FactorSource]) -> SmootherConfig:
    """``cfg`` with each threshold a source caps (``relinearize_caps``) at most that cap."""
    capped = {}
    for s in sources:
        for name, cap in getattr(s, "relinearize_caps", {}).items():
            capped[name] = min(capped.get(name, getattr(cfg, name)), cap)
    return dataclasses.replace(cfg, **capped)


class _Fusion:
    """State of one fusion run: the window, the IMU propagator, the factor sources and the result."""

    def __init__(self, imu: ImuData, sensor: ImuSensor, kf: np.ndarray, sources: list[FactorSource], cfg: GraphConfig):
        self.kf, self.sources, self.cfg = kf, sources, cfg
        self.replacing = [s for s in sources if isinstance(s, ReplacingFactorSource)]
        """The sources that remove factors (found once: a runtime Protocol check in every step took 0.14 s of the
        timing walk's 5.2 s fusion under cProfile)."""
        variables = {ch: kind for s in sources for ch, kind in getattr(s, "variables", {}).items()}
        self.sm = KeyframeSmoother(smoother_config(cfg.smoother, sources), variables)
        self.propagator = ImuPropagator(imu, sensor, cfg)
        self.result = FusionResult([])
        self.window_start_ns = int(kf[0])

    def start(self, imu: ImuData, mask: np.ndarray) -> None:
        """Initialise the window at the first keyframe."""
        state0, pose_cov, vel_cov, bias_cov, static = initial_state(imu, mask, int(self.kf[0]), self.cfg.prior)
        err = self.sm.start(0, state0, pose_cov, vel_cov, bias_cov)
        if err:
            raise EstimationError(f"graph mode: the smoother could not be initialised: {err}")
        self.result.events.append(event(EventType.INIT, ns_to_s(int(self.kf[0])), stationary=static))

    def step(self, k: int) -> None:
        """Add keyframe ``k``: propagate, restart after a cut, or add the factors and update (recovering on failure)."""
        tic, cpu = time.perf_counter(), time.process_time()
        t = int(self.kf[k])
        k_prev, prev = self.sm.latest()
        imu_step = self.propagator.step(prev, t)
        self.result.events += imu_step.events
        if imu_step.skipped:  # no IMU reaches this keyframe: it is lost (the cut event covers it)
            return
        if imu_step.cut:
            restart(self.sm, k, imu_step.guess, cut_priors(self.cfg.prior, imu_step.coast_s))
            self.window_start_ns = t
        else:
            step = KeyframeStep(k, t, k_prev, prev, imu_step.guess, imu_step.pim, imu_step.saturated,
                                self.window_start_ns, self.sm)
            graph = gtsam.NonlinearFactorGraph()
            graph.add(gtsam.CombinedImuFactor(X(k_prev), V(k_prev), X(k), V(k), B(k_prev), B(k), imu_step.pim))
            values = state_values(k, step.guess)
            for source in self.sources:
                self.result.events += source.add_to(step, graph, values)
            err = self.sm.update(k, step.guess, graph, values,
                                 [i for s in self.replacing for i in s.factors_to_remove()])
            if err:
                self.result.events.append(recover(self.sm, k_prev, k, step.guess, err, self.cfg.prior))
                self.window_start_ns = t
            else:
                for s in self.replacing:
                    s.placed(self.sm.new_factor_indices())
        self.result.update_s.append(time.perf_counter() - tic)
        self.result.update_cpu_s.append(time.process_time() - cpu)

    def close(self) -> FusionResult:
        """Output every key; report keys whose marginals GTSAM could not give."""
        self.result.states = self.sm.close()
        if self.sm.marginal_failures:
            self.result.events.append(event(EventType.MARGINALS_UNAVAILABLE, ns_to_s(int(self.kf[-1])),
                                            count=self.sm.marginal_failures))
        return self.result


def fuse(imu: ImuData, sensor: ImuSensor, meas: list[RelativePose], cfg: GraphConfig, *,
         wheel: tuple[WheelData, WheelSensor] | None = None, sources: tuple[FactorSource, ...] = (),
         keyframes_ns: np.ndarray | None = None) -> FusionResult:
    """Run the sliding-window fusion. ``imu`` is on the camera time axis; ``meas`` are body relative poses;
    ``wheel`` (robot: data and sensor, camera clock) vetoes standstills while the base drives; ``sources`` are
    further factor sources (wheel odometry, foot IMU), called after the relative poses and standstills;
    ``keyframes_ns`` further keyframe stamps (camera clock, ns: the camera's frames when no relative poses set them).
    Raises ``EstimationError`` when the IMU cannot carry a window (fewer than 2 samples or keyframes)."""
    if len(imu) < 2:
        raise EstimationError("graph mode needs IMU data: fewer than 2 IMU samples")
    kf, imu_only = keyframe_times(meas, imu, cfg, keyframes_ns)
    if len(kf) < 2:
        raise EstimationError(f"graph mode: the IMU spans {_span_s(imu):.3f} s, fewer than 2 keyframes fit inside it "
                              f"(IMU-only keyframes every {cfg.smoother.imu_only_period_s} s)")
    events = [event(EventType.IMU_ONLY, ns_to_s(a), ns_to_s(b)) for a, b in imu_only]
    mask = imu_still_mask(imu, sensor, cfg.standstill)
    still = np.zeros(len(kf) - 1, bool)
    if cfg.standstill.enabled:
        still = still_intervals(kf, imu, mask, cfg.standstill, wheel)
    events += [event(EventType.ZUPT, a, b) for a, b in runs_of(still, ns_to_s(kf))]
    too_long = [(m.t1_ns - m.t0_ns) / NS_PER_S > cfg.relpose.max_span_s for m in meas]
    events += [event(EventType.RELPOSE_TOO_LONG, ns_to_s(m.t0_ns), ns_to_s(m.t1_ns))
               for m, long in zip(meas, too_long) if long]
    relposes = RelPoseSource([m for m, long in zip(meas, too_long) if not long], kf, cfg.relpose)
    run = _Fusion(imu, sensor, kf, [relposes, StandstillSource(still, cfg.standstill), *sources], cfg)
    run.result.events = events
    run.start(imu, mask)
    for k in range(1, len(kf)):
        run.step(k)
    result = run.close()
    result.relposes_fused = relposes.fused
    return result
