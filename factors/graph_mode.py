"""``run --mode graph``: the hybrid estimator. Learned (or oracle / file) relative poses, IMU
preintegration and standstill factors fused in a sliding-window smoother (``factors/graph/``).

This module is the sequence level: the measurement source, NUC freezes, the camera-IMU time offset
(recorded IMU stamps = true time + offset; the IMU is moved onto the camera's clock), then
:func:`~hybrid_tio.factors.graph.fusion.fuse`.

Events (``run.json``, :class:`~hybrid_tio.core.events.EventType`): ``init``, ``time_offset``,
``zupt`` (standstill intervals), ``nuc_freeze`` (with the measurements it affected), ``imu_only``
(no measurements), ``imu_gap_bridged``, ``imu_gap_cut`` (keyframes inside the gap are skipped and the
window restarts after it), ``imu_saturated``, ``relpose_gated`` (chi-square gate),
``relpose_gate_reopened`` (admitted after ``gate_max_consecutive`` rejections in a row),
``relpose_too_long``, ``relpose_outside_window``, ``measurement_skipped`` (bad rows of
measurements.csv), ``recovery`` (smoother exception, re-initialised from the last good estimate),
``marginals_unavailable``.

Status: ``ok``, or ``failed`` when not one relative pose was fused (the output is then IMU-only dead
reckoning; ``measurements_used`` counts the fused factors).
"""
from __future__ import annotations

import copy
import dataclasses
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from hybrid_tio.core.conventions import ns_to_s
from hybrid_tio.core.errors import DataError, EstimationError
from hybrid_tio.core.estimator import EstimatorOutput, RunOptions
from hybrid_tio.core.events import EventType, RunEvent, event
from hybrid_tio.core.relpose import RelativePose, compose_runs, read_measurements
from hybrid_tio.core.sequence import ImuData, Sequence
from hybrid_tio.core.trajectory import Trajectory
from hybrid_tio.factors.clock import camera_clock_offset, offset_event
from hybrid_tio.factors.graph.fusion import FusionResult, fuse
from hybrid_tio.factors.graph.propagation import imu_rate_poses
from hybrid_tio.factors.graph.sensor_selection import sensors_to_use
from hybrid_tio.factors.graph.sensor_sources import sensor_sources, start_foot_stances
from hybrid_tio.factors.graph_config import GraphConfig, graph_config_from_params
from hybrid_tio.factors.nuc import Freeze, apply_freezes, detect_freezes, frame_changes, widen
from hybrid_tio.factors.oracle import oracle_relative_poses, parse_oracle_sigmas
from hybrid_tio.factors.time_offset import OffsetEstimate, estimate_time_offset, offset_pose_covariance, shift_imu

DECODED_FRAMES_BYTES = 256 * 2**20
"""Decoded thermal frames kept during a run for graph mode's passes over the stream (offset, NUC, network), bytes:
all of a 60 s 128x96 walk at 15 Hz (22 MB), the first 27 s of 640x512 frames at 15 Hz."""


def measurement_source(seq: Sequence, opts: RunOptions,
                       cfg: GraphConfig) -> tuple[list[RelativePose], list[RunEvent], str, float]:
    """Relative poses from ``opts.measurements``, the oracle (``opts.oracle``), or the network
    (``inference.estimate_end2end``: body frame, GTSAM-order covariances).
    Returns (measurements, events, source name, factor inflation): the inflation is the model's
    ``graph_scale`` for the sequence's platform (``learned.bundle.PlatformCalibration``), 1 for files and the
    oracle; it multiplies ``relpose.cov_scale`` in the fusion, not the measurements written out."""
    if opts.measurements is not None:
        meas, skipped = read_measurements(opts.measurements)
        events = [event(EventType.MEASUREMENT_SKIPPED, _t_of(msg), message=msg) for msg in skipped]
        return meas, events, f"measurements:{opts.measurements}", 1.0
    if opts.oracle is not None:
        s_rot, s_trans = parse_oracle_sigmas(opts.oracle)
        stamps = seq.thermal.stamps_ns[:: max(1, cfg.smoother.keyframe_stride)]
        rng = np.random.default_rng(opts.seed)
        meas = oracle_relative_poses(seq.groundtruth_or_raise(), stamps, s_rot, s_trans, rng)
        return meas, [], f"oracle:{s_rot},{s_trans}", 1.0
    try:
        from hybrid_tio.learned import inference
    except ImportError as exc:
        raise EstimationError(f"graph mode without --measurements or --oracle needs the network "
                              f"(hybrid_tio.learned.inference), which cannot be imported: {exc}") from None
    # the network runs with its own defaults: the graph's --set keys belong to GraphConfig, not to InferenceConfig;
    # its IMU is already on the clock the graph chose (estimate_graph), so it is not shifted again
    out = inference.estimate_end2end(seq, dataclasses.replace(opts, params={"clock.offset": "none"}))
    inflation = float(out.info.get("cov_calibration", {}).get("graph_scale", 1.0))
    return list(out.measurements or []), [], str(opts.model or inference.DEFAULT_MODEL), inflation


def _t_of(message: str) -> float | None:
    """The ``(t0=<ns> ns)`` stamp in a ``read_measurements`` message, in s."""
    if "(t0=" in message:
        try:
            return ns_to_s(int(message.split("(t0=")[1].split(" ")[0]))
        except ValueError:
            return None
    return None


def _detect_freezes(seq: Sequence, cfg: GraphConfig) -> list[Freeze]:
    """NUC freezes of the thermal stream (from its pixels alone)."""
    if not cfg.nuc.enabled or len(seq.thermal) <= 2:
        return []
    mad, level = frame_changes(seq.thermal, cfg.nuc.stride)
    return detect_freezes(seq.thermal.stamps_ns, mad, cfg.nuc, level)


def _nuc_freezes(meas: list[RelativePose], freezes: list[Freeze],
                 cfg: GraphConfig) -> tuple[list[RelativePose], list[RunEvent]]:
    """Drop or inflate the measurements spanning the NUC ``freezes``; one event per freeze."""
    if not freezes:
        return meas, []
    wide = widen(freezes, cfg.nuc.margin_s)
    meas, hit = apply_freezes(meas, wide, cfg.nuc)
    events = []
    for f, (a, b) in zip(freezes, wide):
        n = sum(1 for m in hit if m.t0_ns < b and m.t1_ns > a)
        events.append(event(EventType.NUC_FREEZE, ns_to_s(f.t_start_ns), ns_to_s(f.t_end_ns), frames=f.frames,
                            offset_step_counts=f.offset_step_counts, affected_measurements=n, action=cfg.nuc.action))
    return meas, events


def _time_offset(seq: Sequence, meas: list[RelativePose], independent: tuple[OffsetEstimate, str | None] | None,
                 cfg: GraphConfig, imu_free: bool) -> tuple[float, RunEvent, float]:
    """The camera-IMU offset (s) to apply, its event and its one-sigma error (s; 0 for a fixed or unobservable
    offset, ``TimeOffsetConfig.error_sigma_s`` of its source otherwise): fixed, the IMU-free sensors' estimate
    (``independent``: images, or a robot's wheels, with its source), or from the measurements when that leaves it
    unobservable and the measurements do not read the IMU (``imu_free``: the oracle). The network's rotations
    follow the IMU clock, so they always 'find' an offset near 0: a 12 s walk with +1.2 s gave -0.007 s, marked
    observable; without the images the offset stays unobservable."""
    if cfg.time_offset.mode == "fixed":
        return cfg.time_offset.value_s, offset_event(seq, cfg.time_offset.value_s, "fixed"), 0.0
    est, used_source = independent if independent is not None else (None, None)
    if (est is None or not est.observable) and (imu_free or cfg.time_offset.source == "measurements"):
        est, used_source = estimate_time_offset(meas, seq.imu, cfg.time_offset), "measurements"
    assert est is not None  # source "images" always gives an independent estimate
    sigma = cfg.time_offset.error_sigma_s(used_source, est.span_s) if est.observable else 0.0
    return est.offset_s, offset_event(seq, est.offset_s, "estimate", est, used_source, sigma_s=sigma), sigma


def _independent_offset(seq: Sequence, cfg: GraphConfig) -> tuple[OffsetEstimate, str | None] | None:
    """The offset from the IMU-free sensors (``factors.clock.camera_clock_offset``: thermal images, a robot's
    wheels) with its source, when the config asks for it (before the network runs)."""
    if cfg.time_offset.mode != "estimate" or cfg.time_offset.source != "images":
        return None
    return camera_clock_offset(seq, cfg.time_offset)


def _timing_info(res: FusionResult) -> dict[str, float | None]:
    """Median and 95th percentile of the per-keyframe wall and CPU times, ms."""
    out: dict[str, float | None] = {}
    for name, values in (("update_ms", res.update_s), ("update_cpu_ms", res.update_cpu_s)):
        out[f"{name}_median"] = 1e3 * float(np.median(values)) if values else None
        out[f"{name}_p95"] = 1e3 * float(np.percentile(values, 95)) if values else None
    return out


def _pose_covariances(res: FusionResult, imu: ImuData, sigma_s: float) -> np.ndarray:
    """(N, 6, 6) keyframe pose marginals, widened by an offset error of ``sigma_s`` (``offset_pose_covariance``)."""
    covs = np.array([s.pose_cov for s in res.states]).reshape(-1, 6, 6)
    if sigma_s > 0 and len(res.states):
        covs = covs + offset_pose_covariance(np.array([s.t_ns for s in res.states]),
                                             np.array([s.pose for s in res.states]),
                                             np.array([s.vel for s in res.states]),
                                             np.array([s.bias.gyroscope() for s in res.states]), imu, sigma_s)
    return covs


def _trajectory(res: FusionResult, covs: np.ndarray, imu: ImuData, seq: Sequence, opts: RunOptions,
                cfg: GraphConfig) -> Trajectory:
    """Keyframe poses with covariances ``covs``, or IMU-rate poses (``imu_rate_output``; covariances only exist at
    keyframes)."""
    lost = [(e.t_s, e.t_end_s) for e in res.events if e.type is EventType.IMU_GAP_CUT]
    if opts.imu_rate_output:
        t_ns, poses = imu_rate_poses(res.states, imu, seq.sensors.imu, cfg)
        return Trajectory(ns_to_s(t_ns), poses, lost=lost)
    stamps = np.array([ns_to_s(s.t_ns) for s in res.states])
    return Trajectory(stamps, np.array([s.pose for s in res.states]), covariances=covs, lost=lost)


def estimate_graph(seq: Sequence, opts: RunOptions) -> EstimatorOutput:
    """The ``graph`` mode: (Sequence, RunOptions) -> EstimatorOutput (see module docstring)."""
    seq.thermal.keep_decoded(DECODED_FRAMES_BYTES)
    try:
        return _estimate_graph(seq, opts)
    finally:
        seq.thermal.keep_decoded(0)


def _estimate_graph(seq: Sequence, opts: RunOptions) -> EstimatorOutput:
    cfg = graph_config_from_params(opts.params)
    if seq.imu is None or len(seq.imu) < 2:
        raise DataError(seq.root / "imu" / "data.csv", "graph mode needs the body IMU: fewer than 2 samples")
    used = sensors_to_use(seq, cfg.sensors)
    # The foot ZUPT-INS (in a child process for a long foot IMU) and the NUC detector need neither the offset nor
    # the network: they run beside it.
    with ThreadPoolExecutor(max_workers=2, thread_name_prefix="graph-inputs") as pool:
        foot = start_foot_stances(seq, used, pool, cfg.foot)
        freezes = pool.submit(_detect_freezes, seq, cfg)
        # The offset from the IMU-free sensors comes first, so that the network reads IMU windows of the right time.
        independent = _independent_offset(seq, cfg)
        net_seq = seq
        if independent is not None and independent[0].observable and opts.measurements is None \
                and opts.oracle is None:
            net_seq = copy.copy(seq)
            net_seq.imu = shift_imu(seq.imu, independent[0].offset_s)
        meas, events, source, inflation = (measurement_source(net_seq, opts, cfg) if "thermal" in used
                                           else ([], [], None, 1.0))
        meas, nuc_events = _nuc_freezes(meas, freezes.result(), cfg)
        imu_free = opts.oracle is not None or (opts.measurements is not None and cfg.time_offset.measurements_imu_free)
        offset, offset_event, offset_sigma = _time_offset(seq, meas, independent, cfg, imu_free=imu_free)
        events += [*nuc_events, offset_event]
        imu = shift_imu(seq.imu, offset)
        extra = sensor_sources(seq, used, cfg, imu, foot)
    has_wheel = seq.platform == "robot" and seq.wheel is not None and seq.sensors.wheel is not None
    wheel = (seq.wheel, seq.sensors.wheel) if has_wheel else None
    camera_keys = extra["rgb"].keyframe_stamps() if "rgb" in extra and "thermal" not in used else None
    fuse_cfg = dataclasses.replace(cfg, relpose=dataclasses.replace(cfg.relpose,
                                                                    cov_scale=cfg.relpose.cov_scale * inflation))
    fused_meas = meas if opts.oracle is not None else compose_runs(meas, cfg.smoother.keyframe_stride)
    res = fuse(imu, seq.sensors.imu, fused_meas, fuse_cfg, wheel=wheel, sources=tuple(extra.values()),
               keyframes_ns=camera_keys)
    events += res.events
    extra_fused = {f"{name}_factors": s.fused for name, s in extra.items()}
    if "thermal" in used and not res.relposes_fused:
        rest = "" if any(extra_fused.values()) else ": status failed, the trajectory is IMU dead reckoning"
        events.append(event(EventType.WARNING, None,
                            message=f"not one relative pose was fused ({len(fused_meas)} offered){rest}"))
    stamps = np.array([ns_to_s(s.t_ns) for s in res.states])
    info = {"model": source, "relpose_inflation": inflation, "keyframes": len(res.states), "time_offset_s": offset,
            "measurements_offered": len(fused_meas),
            "measurements_used": res.relposes_fused, "sensors_used": list(used), **extra_fused, **_timing_info(res)}
    pose_covs = _pose_covariances(res, imu, offset_sigma)
    covariances = (stamps, pose_covs, np.array([s.vel_cov for s in res.states]))
    status = "ok" if res.relposes_fused or any(extra_fused.values()) else "failed"
    return EstimatorOutput(trajectory=_trajectory(res, pose_covs, imu, seq, opts, cfg), status=status,
                           events=sorted(events, key=lambda e: (e.t_s is None, e.t_s or 0.0)), measurements=meas,
                           keyframe_covariances=covariances, info=info, config=cfg)
