"""Typed run events: the one vocabulary every estimator uses for ``run.json``'s ``events`` list.

An event marks a moment or an interval of a run (times in seconds on the sequence's camera clock,
as in ``trajectory.tum``) and says what happened there: a repair of the input, a recovery of the
smoother, a gated measurement, a ZUPT interval. Estimators build :class:`RunEvent` values; the runner
serialises them with :meth:`RunEvent.to_dict`. ``docs/format.md`` documents the schema.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum
from typing import Any


class EventType(str, Enum):
    """Every kind of event a run can record. The value is what ``run.json`` stores."""

    # start-up
    INIT = "init"
    """The estimator's initial state was set (``details``: ``stationary``)."""
    STATIC_INIT = "static_init"
    """Tilt and gyro bias initialised from a stationary window (interval, ``details``: ``gyro_bias``)."""
    TIME_OFFSET = "time_offset"
    """The camera-IMU clock offset applied (``details``: ``offset_s``, ``observable``, ``source``)."""
    # input repairs: every sample the run did not use as read is recorded by one of these
    IMU_SAMPLES_DROPPED = "imu_samples_dropped"
    """IMU rows dropped as unusable: non-finite or outside the declared range (``details``: ``stream``,
    ``samples``, ``reason``); the samples either side are bridged."""
    WHEEL_SAMPLES_DROPPED = "wheel_samples_dropped"
    """Wheel rows dropped as unusable (``details``: ``stream``, ``samples``, ``reason``)."""
    IMU_GAP = "imu_gap"
    """A hole in an IMU stream longer than the sequence reader allows (interval, ``details``: ``stream``,
    ``duration_s``); how an estimator crossed it is :attr:`IMU_GAP_BRIDGED` or :attr:`IMU_GAP_CUT`."""
    IMU_GAP_BRIDGED = "imu_gap_bridged"
    """A short IMU gap integrated across with inflated noise (interval)."""
    IMU_GAP_CUT = "imu_gap_cut"
    """A long IMU gap: the chain was cut and restarted, or linked by a weak prior (interval, ``message``)."""
    IMU_SATURATED = "imu_saturated"
    """Samples at the sensor's range limit, used but flagged (interval, ``details``: ``samples``, and
    ``stream`` where the estimator reads more than one IMU)."""
    NUC_FREEZE = "nuc_freeze"
    """A frozen thermal run (NUC/FFC shutter), detected from the images (interval)."""
    # measurements
    MEASUREMENT_SKIPPED = "measurement_skipped"
    """A measurement that could not be read or formed (a bad row of ``measurements.csv``; ``message``)."""
    RELPOSE_TOO_LONG = "relpose_too_long"
    """A relative pose spanning more than the allowed time, not fused (interval)."""
    RELPOSE_OUTSIDE_WINDOW = "relpose_outside_window"
    """A relative pose whose start left the smoother's window, not fused (interval)."""
    RELPOSE_GATED = "relpose_gated"
    """A relative pose rejected by the chi-square gate (interval, ``details``: ``chi2``)."""
    RELPOSE_GATE_REOPENED = "relpose_gate_reopened"
    """The gate accepted a measurement after repeated rejections (interval, ``details``: ``chi2``)."""
    VISION_REJECTED = "vision_rejected"
    """A visual update rejected against the IMU prediction: the VIO's (``details``: ``imu_error``) or a graph camera
    direction between two keyframes (interval; ``details``: ``chi2``, the squared Mahalanobis distance, ``cos``, the
    cosine to the predicted direction, ``camera``)."""
    ZUPT = "zupt"
    """A zero-velocity interval that was fused (interval)."""
    ZUPT_LONG_STOP = "zupt_long_stop"
    """A zero-velocity interval long enough to risk sticking (interval)."""
    IMU_ONLY = "imu_only"
    """An interval with no measurement but the IMU (interval)."""
    # tracking state
    LOST = "lost"
    """Tracking lost (``details``: ``reason``, and ``tracked`` features when few were)."""
    RECOVERED = "recovered"
    """Tracking recovered after :attr:`LOST`."""
    LOST_UNTIL_END = "lost_until_end"
    """Tracking stayed lost until the end of the run."""
    # smoother health
    RECOVERY = "recovery"
    """The smoother failed (or an update was rolled back) and was restarted from the last good state
    (``message``: the error or the reason)."""
    MARGINALS_UNAVAILABLE = "marginals_unavailable"
    """Marginal covariances could not be computed (``details``: ``count``)."""
    # generic
    WARNING = "warning"
    """Something the user should know (``message``), e.g. why a run without an error has status ``failed``."""
    ERROR = "error"
    """The run failed (``message``; ``details``: ``traceback``)."""


@dataclass(frozen=True)
class RunEvent:
    """One event of a run. Times are seconds on the camera clock; ``t_end_s`` marks an interval."""

    type: EventType
    """What happened."""
    t_s: float | None
    """When it happened (s), or None for an event of the whole run."""
    t_end_s: float | None = None
    """End of the interval (s), or None for a moment."""
    message: str | None = None
    """A human-readable line; errors carry the exception's text here."""
    details: Mapping[str, Any] = field(default_factory=dict)
    """Type-specific fields (JSON-serialisable), listed in :class:`EventType`'s docs."""

    def __post_init__(self) -> None:
        if not isinstance(self.type, EventType):
            object.__setattr__(self, "type", EventType(self.type))
        for name in ("t_s", "t_end_s"):
            v = getattr(self, name)
            if v is not None and not math.isfinite(float(v)):
                raise ValueError(f"event {self.type.value}: {name} must be finite, got {v!r}")
        if self.t_s is not None and self.t_end_s is not None and self.t_end_s < self.t_s:
            raise ValueError(f"event {self.type.value}: t_end_s {self.t_end_s} < t_s {self.t_s}")
        reserved = {"type", "t_s", "t_end_s", "message"} & set(self.details)
        if reserved:
            raise ValueError(f"event {self.type.value}: details may not use the reserved keys {sorted(reserved)}")

    def to_dict(self) -> dict[str, Any]:
        """The ``run.json`` form: ``{"type", "t_s", ["t_end_s"], ["message"], **details}``."""
        out: dict[str, Any] = {"type": self.type.value, "t_s": None if self.t_s is None else float(self.t_s)}
        if self.t_end_s is not None:
            out["t_end_s"] = float(self.t_end_s)
        if self.message is not None:
            out["message"] = self.message
        out.update(self.details)
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RunEvent:
        """Inverse of :meth:`to_dict` (for readers of ``run.json``)."""
        rest = {k: v for k, v in d.items() if k not in ("type", "t_s", "t_end_s", "message")}
        return cls(EventType(d["type"]), d.get("t_s"), d.get("t_end_s"), d.get("message"), rest)


def event(kind: EventType, t_s: float | None, t_end_s: float | None = None, message: str | None = None,
          **details: Any) -> RunEvent:
    """Shorthand: ``event(EventType.ZUPT, 1.0, 2.5)`` or ``event(EventType.RELPOSE_GATED, 3.0, 3.2, chi2=40.1)``."""
    return RunEvent(kind, t_s, t_end_s, message, details)
