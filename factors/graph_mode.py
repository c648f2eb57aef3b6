"""``run --mode graph``: the hybrid estimator. Learned (or oracle / file) relative poses, IMU
preintegration and standstill factors fused in a sliding-window smoother.

Time axis: the camera's (thermal stamps = true time). IMU stamps are moved onto it with the
estimated offset (recorded IMU stamps = true time + offset). Keyframes are the measurements' end
points (the network's rate); stretches without measurements get IMU-only keyframes.

Events (``run.json``; each has ``t_s``, intervals also ``t_end_s``): ``init``, ``time_offset``,
``zupt`` (standstill intervals), ``nuc_freeze`` (with the measurements it affected), ``imu_only``
(no measurements), ``imu_gap_bridged``, ``imu_gap_cut`` (keyframes inside the gap are skipped and the
window restarts after it), ``imu_saturated``, ``relpose_gated`` (chi-square gate), ``relpose_gate_reopened`` (admitted after
``gate_max_consecutive`` rejections in a row), ``relpose_too_long``,
``relpose_outside_window``, ``measurement_skipped`` (bad rows of measurements.csv), ``recovery``
(smoother exception, re-initialised from the last good estimate), ``marginals_unavailable``.
"""
from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field

import gtsam
import numpy as np

from hybrid_tio.core.conventions import NS_PER_S, gravity_aligned_rotation, make_T, ns_to_s, relative_pose
from hybrid_tio.core.errors import DataError
from hybrid_tio.core.estimator import EstimatorOutput, RunOptions
from hybrid_tio.core.relpose import RelativePose, read_measurements
from hybrid_tio.core.sensors import ImuSensor, WheelSensor
from hybrid_tio.core.sequence import ImuData, Sequence, WheelData
from hybrid_tio.core.trajectory import Trajectory
from hybrid_tio.factors.graph_config import GraphConfig, PriorConfig, graph_config_from_params
from hybrid_tio.factors.image_rotation import image_rotations
from hybrid_tio.factors.nuc import apply_freezes, detect_freezes, frame_changes, widen
from hybrid_tio.factors.oracle import oracle_relative_poses, parse_oracle_sigmas
from hybrid_tio.factors.preintegration import LongImuGap, integrate_window, make_preintegration_params
from hybrid_tio.factors.relpose_factor import mahalanobis, make_relpose_factor
from hybrid_tio.factors.smoother import B, V, X, KeyframeSmoother, KeyState, state_values
from hybrid_tio.factors.standstill import imu_still_mask, runs_of, standstill_factors, still_intervals
from hybrid_tio.factors.time_offset import estimate_time_offset, shift_imu


@dataclass
class FusionResult:
    """Smoothed keyframe states, events, and per-update timings (s)."""

    states: list[KeyState]
    events: list[dict] = field(default_factory=list)
    update_s: list[float] = field(default_factory=list)
    """Wall time of each keyframe step: preintegration, factor construction, smoother update, marginals."""
    update_cpu_s: list[float] = field(default_factory=list)
    """Process CPU time of each keyframe step (insensitive to other load on the machine)."""


def keyframe_times(meas: list[RelativePose], imu: ImuData, cfg: GraphConfig) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Keyframe stamps (ns) inside the IMU's span and the measurement-free stretches filled by IMU-only keys."""
    lo, hi = int(imu.stamps_ns[0]), int(imu.stamps_ns[-1])
    ends = np.unique(np.array([t for m in meas for t in (m.t0_ns, m.t1_ns)], dtype=np.int64))
    ends = ends[(ends >= lo) & (ends <= hi)]
    period = int(cfg.smoother.imu_only_period_s * NS_PER_S)
    if len(ends) == 0:
        return np.arange(lo, hi + 1, period, dtype=np.int64), [(lo, hi)]
    gaps = np.flatnonzero(np.diff(ends) > cfg.smoother.max_keyframe_gap_s * NS_PER_S)
    fill = [np.arange(ends[g] + period, ends[g + 1] - period // 2, period, dtype=np.int64) for g in gaps]
    return np.unique(np.concatenate([ends, *fill])), [(int(ends[g]), int(ends[g + 1])) for g in gaps]


def initial_state(imu: ImuData, still: np.ndarray, t0_ns: int, cfg: PriorConfig) -> tuple[KeyState, np.ndarray, np.ndarray, np.ndarray, bool]:
    """State and prior covariances at the first keyframe: roll and pitch from the first accelerometer
    window (yaw 0, position 0), gyro bias from its mean when the window is stationary."""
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
    bias_cov = np.diag([cfg.accel_bias_sigma**2] * 3 + [cfg.gyro_bias_sigma**2] * 3)
    return KeyState(int(t0_ns), make_T(R0, np.zeros(3)), np.zeros(3), bias), pose_cov, np.eye(3) * v_sig**2, bias_cov, static


def _window_kwargs(params: gtsam.PreintegrationCombinedParams, sensor: ImuSensor, cfg: GraphConfig) -> dict:
    """Keyword arguments of ``integrate_window`` for this sensor and config."""
    return dict(params=params, rate_hz=sensor.rate_hz, gap_factor=cfg.imu.gap_factor, max_gap_s=cfg.imu.max_gap_s,
                gap_noise_scale=cfg.imu.gap_noise_scale, saturation=(sensor.saturation_gyro, sensor.saturation_accel),
                saturation_noise_scale=cfg.imu.saturation_noise_scale)


def _fallback_covs(cfg: PriorConfig, vel_sigma: float, extra_pos: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    pose = np.diag([cfg.reinit_rot_sigma_rad**2] * 3 + [(cfg.reinit_pos_sigma_m + extra_pos) ** 2] * 3)
    return pose, np.eye(3) * vel_sigma**2, np.diag([cfg.accel_bias_sigma**2] * 3 + [cfg.gyro_bias_sigma**2] * 3)


def fuse(imu: ImuData, sensor: ImuSensor, meas: list[RelativePose], cfg: GraphConfig, *,
         wheel: tuple[WheelData, WheelSensor] | None = None) -> FusionResult:
    """Run the sliding-window fusion. ``imu`` is on the camera time axis; ``meas`` are body relative poses;
    ``wheel`` (robot: data and sensor, camera clock) vetoes standstills while the base drives."""
    if len(imu) < 2:
        raise ValueError("graph mode needs IMU data: fewer than 2 IMU samples")
    params = make_preintegration_params(sensor, integration_sigma=cfg.imu.integration_sigma, noise_scale=cfg.imu.noise_scale)
    window_kw = _window_kwargs(params, sensor, cfg)
    kf, imu_only = keyframe_times(meas, imu, cfg)
    if len(kf) < 2:
        raise ValueError("graph mode: fewer than 2 keyframes inside the IMU's time span")
    events: list[dict] = [{"type": "imu_only", "t_s": ns_to_s(a), "t_end_s": ns_to_s(b)} for a, b in imu_only]
    mask = imu_still_mask(imu, sensor, cfg.standstill)
    still = still_intervals(kf, imu, mask, cfg.standstill, wheel) if cfg.standstill.enabled else np.zeros(len(kf) - 1, bool)
    kf_s = ns_to_s(kf)
    events += [{"type": "zupt", "t_s": a, "t_end_s": b} for a, b in runs_of(still, kf_s)]
    long = [m for m in meas if (m.t1_ns - m.t0_ns) / NS_PER_S > cfg.relpose.max_span_s]
    events += [{"type": "relpose_too_long", "t_s": ns_to_s(m.t0_ns), "t_end_s": ns_to_s(m.t1_ns)} for m in long]
    index_of = {int(t): k for k, t in enumerate(kf)}
    by_end: dict[int, list[RelativePose]] = {}
    for m in meas:
        if (m.t1_ns - m.t0_ns) / NS_PER_S <= cfg.relpose.max_span_s:
            by_end.setdefault(int(m.t1_ns), []).append(m)

    sm = KeyframeSmoother(cfg.smoother)
    state0, pc, vc, bc, static = initial_state(imu, mask, int(kf[0]), cfg.prior)
    err = sm.start(0, state0, pc, vc, bc)
    if err:
        raise RuntimeError(f"graph mode: the smoother could not be initialised: {err}")
    events.append({"type": "init", "t_s": kf_s[0], "stationary": static})
    result = FusionResult([], events)
    rc = cfg.relpose
    reported: set[tuple[str, int]] = set()
    t_started = int(kf[0])
    gated_in_a_row = 0
    for k in range(1, len(kf)):
        tic, cpu = time.perf_counter(), time.process_time()
        t = int(kf[k])
        kp, prev = sm.latest()
        pim = gtsam.PreintegratedCombinedMeasurements(params, prev.bias)
        try:
            rep = integrate_window(pim, imu, prev.t_ns, t, **window_kw)
        except LongImuGap as gap:
            if ("cut", gap.t_before_ns) not in reported:
                reported.add(("cut", gap.t_before_ns))
                events.append({"type": "imu_gap_cut", "t_s": ns_to_s(gap.t_before_ns), "t_end_s": ns_to_s(gap.t_after_ns), "message": str(gap)})
            if t < gap.t_after_ns:  # no IMU reaches this keyframe: it is skipped (reported as lost)
                continue
            dt = (t - prev.t_ns) / NS_PER_S
            guess = KeyState(t, make_T(prev.pose[:3, :3], prev.pose[:3, 3] + prev.vel * dt), prev.vel.copy(), prev.bias)
            covs = _fallback_covs(cfg.prior, cfg.prior.cut_vel_sigma_mps, cfg.prior.cut_vel_sigma_mps * dt)
            _restart(sm, k, guess, covs, events)
            t_started = t
            result.update_s.append(time.perf_counter() - tic)
            result.update_cpu_s.append(time.process_time() - cpu)
            continue
        if rep.saturated:
            events.append({"type": "imu_saturated", "t_s": ns_to_s(prev.t_ns), "t_end_s": ns_to_s(t), "samples": rep.saturated})
        for a, b in rep.bridged:
            if ("bridge", a) not in reported:
                reported.add(("bridge", a))
                events.append({"type": "imu_gap_bridged", "t_s": ns_to_s(a), "t_end_s": ns_to_s(b)})
        nav = pim.predict(prev.nav, prev.bias)
        guess = KeyState(t, nav.pose().matrix(), np.asarray(nav.velocity()), prev.bias)
        graph = gtsam.NonlinearFactorGraph()
        graph.add(gtsam.CombinedImuFactor(X(kp), V(kp), X(k), V(k), B(kp), B(k), pim))
        for m in by_end.get(t, ()):
            i = index_of.get(int(m.t0_ns))
            if i is None or not sm.in_window(i, t):
                events.append({"type": "relpose_outside_window", "t_s": ns_to_s(m.t0_ns), "t_end_s": ns_to_s(t)})
                continue
            if rc.chi2_gate is not None and not rep.saturated and (t - t_started) / NS_PER_S > rc.gate_holdoff_s:
                d2 = mahalanobis(m, relative_pose(sm.current[i].pose, guess.pose), rc)
                if d2 > rc.chi2_gate:
                    if gated_in_a_row < rc.gate_max_consecutive:
                        gated_in_a_row += 1
                        events.append({"type": "relpose_gated", "t_s": ns_to_s(m.t0_ns), "t_end_s": ns_to_s(t), "chi2": d2})
                        continue
                    events.append({"type": "relpose_gate_reopened", "t_s": ns_to_s(m.t0_ns), "t_end_s": ns_to_s(t), "chi2": d2})
            gated_in_a_row = 0
            graph.add(make_relpose_factor(X(i), X(k), m, rc))
        if still[k - 1]:
            for f in standstill_factors(X(kp), X(k), V(k), cfg.standstill):
                graph.add(f)
        err = sm.update(k, guess, graph, state_values(k, guess))
        if err:
            marg = sm.last_marginals(kp)
            infl = cfg.prior.reinit_inflation**2
            covs = tuple(c * infl for c in marg) if marg else _fallback_covs(cfg.prior, cfg.prior.reinit_vel_sigma_mps)
            events.append({"type": "recovery", "t_s": ns_to_s(t), "message": err})
            _restart(sm, k, guess, covs, events)
            t_started = t
        result.update_s.append(time.perf_counter() - tic)
        result.update_cpu_s.append(time.process_time() - cpu)
    result.states = sm.close()
    if sm.marginal_failures:
        events.append({"type": "marginals_unavailable", "t_s": kf_s[-1], "count": sm.marginal_failures})
    return result


def imu_rate_poses(states: list[KeyState], imu: ImuData, sensor: ImuSensor, cfg: GraphConfig) -> tuple[np.ndarray, np.ndarray]:
    """Poses at every IMU stamp between consecutive keyframes, propagated from the earlier keyframe's
    smoothed state and bias (the same preintegration as the factors). Intervals the IMU cannot cross
    (long gaps) are left out. Returns (stamps_ns (M,), poses (M, 4, 4)), keyframes included."""
    params = make_preintegration_params(sensor, integration_sigma=cfg.imu.integration_sigma, noise_scale=cfg.imu.noise_scale)
    kw = _window_kwargs(params, sensor, cfg)
    stamps, poses = [states[0].t_ns], [states[0].pose]
    for a, b in zip(states[:-1], states[1:]):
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


def _restart(sm: KeyframeSmoother, k: int, guess: KeyState, covs: tuple[np.ndarray, np.ndarray, np.ndarray], events: list[dict]) -> None:
    """Re-initialise the window at key ``k`` with priors ``covs`` (pose, velocity, bias)."""
    err = sm.start(k, guess, *covs)
    if err:  # a prior-only graph with positive-definite covariances does not fail; if it does, say so
        events.append({"type": "recovery_failed", "t_s": ns_to_s(guess.t_ns), "message": err})
        raise RuntimeError(f"graph mode: re-initialisation failed at t={ns_to_s(guess.t_ns):.3f} s: {err}")


# ------------------------------------------------------------------------------ sequence level
def measurement_source(seq: Sequence, opts, cfg: GraphConfig) -> tuple[list[RelativePose], list[dict], str]:
    """Relative poses from ``opts.measurements``, the oracle (``opts.oracle``), or the network. Returns
    (measurements, events, source name)."""
    if opts.measurements is not None:
        meas, skipped = read_measurements(opts.measurements)
        events = [{"type": "measurement_skipped", "t_s": _t_of(msg), "message": msg} for msg in skipped]
        return meas, events, f"measurements:{opts.measurements}"
    if opts.oracle is not None:
        s_rot, s_trans = parse_oracle_sigmas(opts.oracle)
        stamps = seq.thermal.stamps_ns[:: max(1, cfg.smoother.keyframe_stride)]
        meas = oracle_relative_poses(seq.groundtruth_or_raise(), stamps, s_rot, s_trans, np.random.default_rng(opts.seed))
        return meas, [], f"oracle:{s_rot},{s_trans}"
    try:
        from hybrid_tio.learned import inference
    except ImportError as exc:
        raise RuntimeError(f"graph mode without --measurements or --oracle needs the network (hybrid_tio.learned.inference), "
                           f"which cannot be imported: {exc}") from None
    predict = getattr(inference, "predict_relative_poses", None)
    if predict is not None:
        meas = list(predict(seq, opts.model))
    else:  # the end-to-end mode yields the same relative poses (body frame, GTSAM-order covariances)
        meas = list(inference.estimate_end2end(seq, opts).measurements or [])
    return meas, [], str(opts.model or getattr(inference, "DEFAULT_MODEL", "models/compact"))


def _t_of(message: str) -> float | None:
    """The ``(t0=<ns> ns)`` stamp in a ``read_measurements`` message, in s."""
    if "(t0=" in message:
        try:
            return ns_to_s(int(message.split("(t0=")[1].split(" ")[0]))
        except ValueError:
            return None
    return None


def estimate_graph(seq: Sequence, opts: RunOptions) -> EstimatorOutput:
    """The ``graph`` mode: (Sequence, RunOptions) -> EstimatorOutput (see module docstring)."""
    cfg = graph_config_from_params(getattr(opts, "params", None))
    imu_path = seq.root / "imu" / "data.csv"
    if seq.imu is None or len(seq.imu) < 2:
        raise DataError(imu_path, "graph mode needs the body IMU: fewer than 2 samples")
    # The offset from the images comes first, so that the network reads IMU windows of the right time.
    from_images = None
    if cfg.time_offset.mode == "estimate" and cfg.time_offset.source == "images":
        from_images = estimate_time_offset(image_rotations(seq.thermal, seq.sensors.thermal), seq.imu, cfg.time_offset,
                                          min_turning=cfg.time_offset.min_turning_windows)
    net_seq = seq
    if from_images is not None and from_images.observable and opts.measurements is None and opts.oracle is None:
        net_seq = copy.copy(seq)
        net_seq.imu = shift_imu(seq.imu, from_images.offset_s)
    meas, events, source = measurement_source(net_seq, opts, cfg)

    if cfg.nuc.enabled and len(seq.thermal) > 2:
        mad, level = frame_changes(seq.thermal, cfg.nuc.stride)
        freezes = detect_freezes(seq.thermal.stamps_ns, mad, cfg.nuc, level)
        wide = widen(freezes, cfg.nuc.margin_s)
        meas, hit = apply_freezes(meas, wide, cfg.nuc)
        for f, (a, b) in zip(freezes, wide):
            n = sum(1 for m in hit if m.t0_ns < b and m.t1_ns > a)
            events.append({"type": "nuc_freeze", "t_s": ns_to_s(f.t_start_ns), "t_end_s": ns_to_s(f.t_end_ns), "frames": f.frames,
                           "offset_step_counts": f.offset_step_counts, "affected_measurements": n, "action": cfg.nuc.action})

    t_first = ns_to_s(int(seq.thermal.stamps_ns[0]))
    if cfg.time_offset.mode == "fixed":
        offset = cfg.time_offset.value_s
        events.append({"type": "time_offset", "t_s": t_first, "offset_s": offset, "mode": "fixed"})
    else:
        est, used_source = from_images, "images"
        if est is None or not est.observable:
            est, used_source = estimate_time_offset(meas, seq.imu, cfg.time_offset), "measurements"
        offset = est.offset_s
        events.append({"type": "time_offset", "t_s": t_first, "offset_s": offset, "observable": est.observable,
                       "contrast": est.contrast, "separation": est.separation, "used": est.used, "mode": "estimate",
                       "source": used_source})
    imu = shift_imu(seq.imu, offset)

    wheel = (seq.wheel, seq.sensors.wheel) if seq.platform == "robot" and seq.wheel is not None and seq.sensors.wheel is not None else None
    res = fuse(imu, seq.sensors.imu, meas, cfg, wheel=wheel)
    events += res.events
    stamps = np.array([ns_to_s(s.t_ns) for s in res.states])
    pose_cov = np.array([s.pose_cov for s in res.states])
    vel_cov = np.array([s.vel_cov for s in res.states])
    lost = [(e["t_s"], e["t_end_s"]) for e in res.events if e["type"] == "imu_gap_cut"]
    if getattr(opts, "imu_rate_output", False):
        t_ns, poses = imu_rate_poses(res.states, imu, seq.sensors.imu, cfg)
        traj = Trajectory(ns_to_s(t_ns), poses, lost=lost)  # per-pose covariances exist only at keyframes
    else:
        traj = Trajectory(stamps, np.array([s.pose for s in res.states]), covariances=pose_cov, lost=lost)
    info = {"model": source, "keyframes": len(res.states), "time_offset_s": offset, "measurements_used": len(meas),
            "update_ms_median": 1e3 * float(np.median(res.update_s)) if res.update_s else None,
            "update_ms_p95": 1e3 * float(np.percentile(res.update_s, 95)) if res.update_s else None,
            "update_cpu_ms_median": 1e3 * float(np.median(res.update_cpu_s)) if res.update_cpu_s else None,
            "update_cpu_ms_p95": 1e3 * float(np.percentile(res.update_cpu_s, 95)) if res.update_cpu_s else None}
    return EstimatorOutput(trajectory=traj, status="ok", events=sorted(events, key=lambda e: (e.get("t_s") is None, e.get("t_s") or 0.0)),
                           measurements=meas, keyframe_covariances=(stamps, pose_cov, vel_cov), info=info)
