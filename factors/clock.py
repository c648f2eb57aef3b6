"""The camera clock for every mode: one image-based camera-IMU offset estimate, shared by the graph and the
classical baselines (``imu``, ``zupt``, ``vio``, ``wheel``), so that all of them output poses on the camera
clock (= true time, the ground truth's) and are scored fairly on misaligned sequences.

Convention (``docs/format.md``, ``truth.time_offset_imu_s``): recorded IMU stamps = true (camera) time +
offset, so the IMU moves onto the camera clock by subtracting it (``time_offset.shift_imu``). The offset is
seen only through rotation: thermal-image rotations (``image_rotation``, pixels only, so independent of the
IMU) against the body gyro (``time_offset.estimate_time_offset``); on a robot the image estimate is not
trusted (``TimeOffsetConfig.images_on_robot``), so there the wheel odometry's yaw windows (``wheel_rotation``,
on the camera clock) take the images' place, and a wheel estimate short of its thresholds is kept when the images'
estimate agrees with it (two independent sources, ``TimeOffsetConfig.wheel_agreement_s``); a robot without wheels
reports it unobservable and applies 0
unless the offset is given (``clock.offset`` / ``time_offset.mode fixed``) or, in the graph, an IMU-free
source pins it.
The foot IMU shares the body IMU's clock unless ``ClockConfig.foot_offset`` gives it its own; wheel odometry is
on the camera clock already.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass

from hybrid_tio.core.conventions import ns_to_s
from hybrid_tio.core.events import EventType, RunEvent, event
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.factors.baseline_config import ClockConfig
from hybrid_tio.factors.graph_config import TimeOffsetConfig
from hybrid_tio.factors.image_rotation import image_rotations
from hybrid_tio.factors.time_offset import OffsetEstimate, estimate_time_offset, shift_imu, trusted
from hybrid_tio.factors.wheel_rotation import wheel_rotations


def camera_clock_offset(seq: Sequence, cfg: TimeOffsetConfig) -> tuple[OffsetEstimate, str | None]:
    """The body IMU's clock offset (s) and its source: thermal-image rotations vs the gyro (``images``), or on a
    robot unless ``cfg.images_on_robot`` its wheel odometry's (``wheel``, or ``wheel+images`` when only the images'
    agreement confirms it; source None and ``used`` 0 without wheels). ``offset_s`` is 0 and ``observable`` False
    when the motion does not pin it (too few turns, too little evidence): one decision for every mode."""
    if seq.platform == "robot" and not cfg.images_on_robot:
        if seq.wheel is None or seq.sensors.wheel is None:
            return OffsetEstimate(0.0, False, 1.0, 0.0, 0), None
        rotations = wheel_rotations(seq.wheel, seq.sensors.wheel, cfg.wheel_window_s, cfg.wheel_sigma_rad)
        est = estimate_time_offset(rotations, seq.imu, cfg, min_turning=cfg.wheel_min_turning_windows,
                                   min_separation_per_window=cfg.wheel_min_separation_per_window)
        if est.observable or cfg.wheel_agreement_s <= 0:
            return est, "wheel"
        images = estimate_time_offset(image_rotations(seq.thermal, seq.sensors.thermal), seq.imu, cfg)
        if images_confirm(est, images, cfg):
            return trusted(est, cfg, 0, 0.0), "wheel+images"
        return est, "wheel"
    return estimate_time_offset(image_rotations(seq.thermal, seq.sensors.thermal), seq.imu, cfg,
                                min_turning=cfg.min_turning_windows), "images"


def images_confirm(wheel: OffsetEstimate, images: OffsetEstimate, cfg: TimeOffsetConfig) -> bool:
    """Whether the thermal images' search (its best offset, trusted or not) confirms the wheel windows' search:
    both inside the range, within ``cfg.wheel_agreement_s`` of each other, and the wheel gap at least
    ``wheel_agreement_min_separation_per_window`` per window and ``min_separation`` in all."""
    return (wheel.inside and images.inside and wheel.separation >= cfg.min_separation
            and wheel.separation >= cfg.wheel_agreement_min_separation_per_window * wheel.used
            and abs(images.found_s - wheel.found_s) <= cfg.wheel_agreement_s)


def offset_event(seq: Sequence, offset_s: float, mode: str, est: OffsetEstimate | None = None,
                 source: str | None = None, **extra) -> RunEvent:
    """The ``time_offset`` event (at the first thermal frame): the applied ``offset_s``, how it was chosen
    (``mode``), and for an estimate its evidence and ``source``."""
    details = dict(offset_s=offset_s, mode=mode, **extra)
    if est is not None:
        details.update(observable=est.observable, contrast=est.contrast, separation=est.separation, used=est.used,
                       span_s=est.span_s, source=source)
    return event(EventType.TIME_OFFSET, ns_to_s(int(seq.thermal.stamps_ns[0])), **details)


@dataclass
class CameraClock:
    """A sequence moved onto the camera clock, and what was applied."""

    seq: Sequence
    """Shallow copy of the input with ``imu`` (and ``foot_imu``) shifted; the input is not modified."""
    offset_s: float
    """Body-IMU offset subtracted from its stamps, s."""
    foot_offset_s: float | None
    """Foot-IMU offset subtracted, s (None: no foot IMU)."""
    observable: bool | None
    """Whether the estimate was observable (``auto``); None when not estimated (``none`` or a number)."""
    event: RunEvent
    """The ``time_offset`` event."""
    estimate: OffsetEstimate | None = None
    """The search behind an ``auto`` offset; None when not estimated."""
    source: str | None = None
    """The estimate's evidence (``camera_clock_offset``)."""

    def error_sigma_s(self, cfg: TimeOffsetConfig) -> float:
        """One-sigma error of the applied offset, s (``TimeOffsetConfig.error_sigma_s`` of an observable estimate;
        0 for a given offset or an unobservable estimate)."""
        if self.estimate is None or not self.estimate.observable:
            return 0.0
        return cfg.error_sigma_s(self.source, self.estimate.span_s)

    def info(self) -> dict[str, float | bool | None]:
        """The ``run.json`` fields: ``time_offset_s``, ``time_offset_observable``, ``foot_time_offset_s``."""
        return {"time_offset_s": self.offset_s, "time_offset_observable": self.observable,
                "foot_time_offset_s": self.foot_offset_s}


def on_camera_clock(seq: Sequence, cfg: ClockConfig, estimate: TimeOffsetConfig | None = None) -> CameraClock:
    """``seq`` with its IMU streams on the camera clock per ``cfg.offset`` (``auto``: ``camera_clock_offset``
    with ``estimate`` settings, default the graph's; ``none``: the raw clock; a number: that offset, s)."""
    est, source = None, None
    if cfg.offset == "auto":
        est, source = camera_clock_offset(seq, estimate or TimeOffsetConfig())
        offset, mode = est.offset_s, "estimate"
    else:
        offset, mode = (0.0, "none") if cfg.offset == "none" else (float(cfg.offset), "fixed")
    foot = None
    if seq.foot_imu is not None:
        foot = offset if cfg.foot_offset == "body" else float(cfg.foot_offset)
    out = copy.copy(seq)
    out.imu = shift_imu(seq.imu, offset)
    if seq.foot_imu is not None:
        out.foot_imu = shift_imu(seq.foot_imu, foot)
    ev = offset_event(seq, offset, mode, est, source, foot_offset_s=foot)
    return CameraClock(out, offset, foot, None if est is None else est.observable, ev, est, source)
