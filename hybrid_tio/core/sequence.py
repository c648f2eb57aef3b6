"""Lazy reader of the on-disk sequence format (``docs/format.md``).

Opening a sequence parses the CSVs and ``sequence.yaml`` (fast) but decodes no image; images
are decoded on access. Structural faults raise ``DataError`` naming the file and line. Rows that
cannot be used as read are dropped by one rule (non-finite values, identical duplicates, IMU samples
beyond the sensor's declared range), so every consumer sees the same samples; each drop is a
``Finding`` for ``validate`` and a typed run event (``Sequence.input_events``) that the runner puts
in every run's ``run.json``. Suspicious data (gaps, saturation) are findings too.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import yaml

from hybrid_tio.core.conventions import ns_to_s
from hybrid_tio.core.errors import ConfigError, DataError
from hybrid_tio.core.events import EventType, RunEvent, event
from hybrid_tio.core.sensors import (
    ImuSensor,
    SensorFieldError,
    Sensors,
    sensors_from_dict,
)
from hybrid_tio.core.trajectory import Trajectory, read_tum

IMU_HEADER = "#timestamp [ns],w_x [rad s^-1],w_y [rad s^-1],w_z [rad s^-1],a_x [m s^-2],a_y [m s^-2],a_z [m s^-2]"
IMAGE_HEADER = "#timestamp [ns],filename"
WHEEL_HEADER = "#timestamp [ns],v [m s^-1],omega [rad s^-1]"

GAP_FACTOR = 2.5
"""A stream gap is any interval longer than this many nominal periods."""
LONG_IMU_GAP_S = 0.5
"""IMU gaps longer than this (s) are errors for ``validate``; estimators cut the IMU chain there."""
SATURATION_FRACTION = 0.999
"""IMU samples at or beyond this fraction of the sensor's range count as saturated (clipped by the sensor)."""
RANGE_TOLERANCE = 0.01
"""An IMU sample beyond its sensor's declared range by more than this fraction cannot have been measured:
it is dropped and its neighbours are bridged (samples between the range and this margin are saturated)."""


@dataclass(frozen=True)
class DroppedRows:
    """Rows of a numeric stream that were read but not used (``reason``), with their stamps (ns) and lines."""

    stream: str
    reason: str
    stamps_ns: np.ndarray
    lines: np.ndarray

    def runs(self) -> list[tuple[int, int, int]]:
        """Runs of consecutive file lines: (first index, last index, count) into ``stamps_ns``."""
        breaks = np.flatnonzero(np.diff(self.lines) != 1) + 1
        starts = np.r_[0, breaks]
        ends = np.r_[breaks, len(self.lines)]
        return [(int(a), int(b) - 1, int(b - a)) for a, b in zip(starts, ends)]


@dataclass
class Finding:
    """Something ``validate`` reports. ``level`` is ``error`` (validate fails), ``warning`` or ``repair``."""

    level: Literal["error", "warning", "repair"]
    path: Path
    message: str
    line: int | None = None
    t_ns: int | None = None

    def __str__(self) -> str:
        where = str(self.path) + (f":{self.line}" if self.line is not None else "")
        when = f" (t={self.t_ns} ns)" if self.t_ns is not None else ""
        return f"[{self.level}] {where}{when}: {self.message}"


def read_numeric_csv(path: Path, ncols: int, findings: list[Finding], *, extra_cols_ok: bool = False,
                     dropped: list[DroppedRows] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Parse ``#timestamp [ns],...`` rows (EuRoC/ASL style; a UTF-8 byte-order mark is accepted). Returns
    (stamps_ns int64, values (N, ncols-1), line numbers). With ``extra_cols_ok`` rows may carry more
    columns (ignored). Rows with NaN/inf (an ``error`` finding) and identical duplicated rows (a
    ``repair``) are dropped and, when ``dropped`` is given, listed there; other faults raise ``DataError``."""
    if not path.is_file():
        raise DataError(path, "file not found")
    stamps, rows, lines = [], [], []
    with path.open("r", encoding="utf-8-sig", errors="replace") as fh:
        for lineno, raw in enumerate(fh, start=1):
            s = raw.strip()
            if not s or s.startswith("#"):
                continue
            parts = s.split(",")
            if len(parts) != ncols and not (extra_cols_ok and len(parts) > ncols):
                raise DataError(path, f"expected {ncols} columns, got {len(parts)}", line=lineno)
            parts = parts[:ncols]
            try:
                t = int(parts[0])
            except ValueError:
                raise DataError(path, f"column 1 (timestamp, integer ns): unparsable value {parts[0][:40]!r}",
                                line=lineno) from None
            try:
                vals = [float(p) for p in parts[1:]]
            except ValueError:
                col = next(k for k, p in enumerate(parts[1:], start=2) if not _is_float(p))
                raise DataError(path, f"column {col}: unparsable value {parts[col - 1][:40]!r}", line=lineno,
                                t_ns=t) from None
            stamps.append(t)
            rows.append(vals)
            lines.append(lineno)
    if not stamps:
        raise DataError(path, "empty stream: no data rows")
    st = np.array(stamps, dtype=np.int64)
    val = np.array(rows, dtype=np.float64).reshape(len(stamps), ncols - 1)
    ln = np.array(lines)
    bad = ~np.all(np.isfinite(val), axis=1)
    if bad.any():
        _drop_note(path, "non-finite value", st, ln, bad, "error",
                   f"{int(bad.sum())} row(s) with NaN/inf dropped (first shown)",
                   findings, dropped)
        st, val, ln = st[~bad], val[~bad], ln[~bad]
        if len(st) == 0:
            raise DataError(path, "empty stream: every row is NaN")
    d = np.diff(st)
    if np.any(d < 0):
        i = int(np.flatnonzero(d < 0)[0]) + 1
        raise DataError(path, f"non-monotonic timestamp {st[i]} after {st[i - 1]}", line=int(ln[i]), t_ns=int(st[i]))
    dup = np.flatnonzero(d == 0) + 1
    if len(dup):
        same = np.all(val[dup] == val[dup - 1], axis=1)
        if not np.all(same):
            i = int(dup[~same][0])
            raise DataError(path, "duplicate timestamp with different values", line=int(ln[i]), t_ns=int(st[i]))
        drop = np.zeros(len(st), bool)
        drop[dup] = True
        _drop_note(path, "duplicated row", st, ln, drop, "repair", f"dropped {len(dup)} duplicated row(s)", findings,
                   dropped)
        st, val, ln = st[~drop], val[~drop], ln[~drop]
    return st, val, ln


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _drop_note(path: Path, reason: str, stamps: np.ndarray, lines: np.ndarray, mask: np.ndarray,
               level: Literal["error", "repair"], message: str, findings: list[Finding],
               dropped: list[DroppedRows] | None) -> None:
    """Record the rows under ``mask`` as dropped: one finding at the first, and a ``DroppedRows`` entry."""
    idx = np.flatnonzero(mask)
    findings.append(Finding(level, path, message, int(lines[idx[0]]), int(stamps[idx[0]])))
    if dropped is not None:
        dropped.append(DroppedRows(path.parent.name, reason, stamps[idx].copy(), lines[idx].copy()))


def imu_range_check(path: Path, stamps: np.ndarray, lines: np.ndarray, gyro: np.ndarray, accel: np.ndarray,
                    sensor: ImuSensor, findings: list[Finding]) -> np.ndarray:
    """Mask of samples beyond the declared range (``RANGE_TOLERANCE``): each axis group gives one error
    finding at its first such row. Samples at the range (saturated, still used) give one warning per group."""
    out = np.zeros(len(stamps), bool)
    groups = (("gyro", gyro, sensor.saturation_gyro, "rad s^-1"), ("accel", accel, sensor.saturation_accel, "m s^-2"))
    for what, values, limit, unit in groups:
        peak = np.max(np.abs(values), axis=1)
        beyond = peak > limit * (1.0 + RANGE_TOLERANCE)
        at = (peak >= SATURATION_FRACTION * limit) & ~beyond
        if beyond.any():
            i = int(np.flatnonzero(beyond)[0])
            message = (f"{int(beyond.sum())} {what} sample(s) beyond the sensor range {limit:g} {unit} "
                       f"(first |value| {peak[i]:.6g}): impossible, dropped and bridged")
            findings.append(Finding("error", path, message, int(lines[i]), int(stamps[i])))
        if at.any():
            i = int(np.flatnonzero(at)[0])
            message = f"{int(at.sum())} {what} sample(s) at the sensor range {limit:g} {unit} (saturated)"
            findings.append(Finding("warning", path, message, int(lines[i]), int(stamps[i])))
        out |= beyond
    return out


def yaml_line(text: str, keys: tuple[str, ...]) -> int | None:
    """1-based line of the value at the key path ``keys`` of a YAML document (as deep as the path
    exists), or None. Composes nodes only: no tag is constructed."""
    try:
        node = yaml.compose(text)
    except yaml.YAMLError:
        return None
    line = None
    for key in keys:
        match = next((v for k, v in node.value if k.value == key), None) if isinstance(node, yaml.MappingNode) else None
        if match is None:
            break
        node, line = match, match.start_mark.line + 1
    return line


def _check_gaps(path: Path, stamps: np.ndarray, lines: np.ndarray, rate_hz: float, findings: list[Finding],
                long_s: float | None) -> list[tuple[int, int]]:
    """Record gaps longer than ``GAP_FACTOR`` periods; returns [(t_before_ns, t_after_ns)]."""
    if len(stamps) < 2:
        return []
    period = 1e9 / rate_hz
    d = np.diff(stamps)
    gaps = []
    for i in np.flatnonzero(d > GAP_FACTOR * period):
        g = int(d[i])
        level = "error" if long_s is not None and g > long_s * 1e9 else "warning"
        findings.append(Finding(level, path, f"gap of {g / 1e9:.3f} s ({g / period:.0f} periods)", int(lines[i + 1]),
                                int(stamps[i + 1])))
        gaps.append((int(stamps[i]), int(stamps[i + 1])))
    return gaps


@dataclass
class ImuData:
    """IMU samples: ``gyro`` (N,3) rad s^-1 and ``accel`` (N,3) m s^-2 (specific force) in the IMU frame."""

    stamps_ns: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    gaps: list[tuple[int, int]] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.stamps_ns)

    def between(self, t0_ns: int, t1_ns: int) -> ImuData:
        """Samples with ``t0_ns <= t <= t1_ns``, chronological (the caller resamples if needed)."""
        i0 = int(np.searchsorted(self.stamps_ns, t0_ns, side="left"))
        i1 = int(np.searchsorted(self.stamps_ns, t1_ns, side="right"))
        return ImuData(self.stamps_ns[i0:i1], self.gyro[i0:i1], self.accel[i0:i1])

    def resample(self, t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Linear interpolation of gyro and accel at ``t_ns`` (clamped at the ends). Only the samples around
        ``t_ns``' span enter ``np.interp``, which then brackets each stamp by the same two samples as over the whole
        stream: the values are the same, and a short window of a long stream costs no copy of it."""
        tq = np.asarray(t_ns, dtype=np.float64)
        lo, hi = 0, len(self.stamps_ns)
        if tq.size:
            lo = max(int(np.searchsorted(self.stamps_ns, int(np.floor(tq.min())), side="right")) - 2, 0)
            hi = min(int(np.searchsorted(self.stamps_ns, int(np.ceil(tq.max())), side="left")) + 2, hi)
        ts = self.stamps_ns[lo:hi].astype(np.float64)
        g = np.stack([np.interp(tq, ts, self.gyro[lo:hi, k]) for k in range(3)], axis=1)
        a = np.stack([np.interp(tq, ts, self.accel[lo:hi, k]) for k in range(3)], axis=1)
        return g, a


@dataclass
class WheelData:
    """Wheel odometry: forward speed ``v`` (m s^-1) and yaw rate ``omega`` (rad s^-1) of the base."""

    stamps_ns: np.ndarray
    v: np.ndarray
    omega: np.ndarray


class ImageStream:
    """Time-indexed, lazily decoded frames of one camera."""

    def __init__(self, folder: Path, stamps_ns: np.ndarray, files: list[Path], lines: np.ndarray,
                 kind: Literal["thermal", "rgb"], shape: tuple[int, int] | None = None):
        self.folder = folder
        self.stamps_ns = stamps_ns
        self.files = files
        self.lines = lines
        self.kind = kind
        self.shape = shape
        """Expected (height, width) in px from ``sequence.yaml``; None = not checked."""
        self._decoded: dict[int, np.ndarray] = {}
        self._decoded_budget = 0
        self._decoded_bytes = 0

    def keep_decoded(self, max_bytes: int) -> None:
        """Keep decoded frames, read-only, up to ``max_bytes`` in all (the first frames loaded), so that several
        passes over the stream (graph mode: the time offset, the NUC detector, the network) decode each frame
        once; 0 drops the kept frames. Safe to share between threads: at worst two decode the same frame."""
        self._decoded_budget = int(max_bytes)
        if not self._decoded_budget:
            self._decoded, self._decoded_bytes = {}, 0

    def __len__(self) -> int:
        return len(self.stamps_ns)

    def index_at(self, t_ns: int) -> int:
        """Index of the frame nearest to ``t_ns``."""
        i = int(np.searchsorted(self.stamps_ns, t_ns))
        if i == 0:
            return 0
        if i >= len(self):
            return len(self) - 1
        return i if self.stamps_ns[i] - t_ns < t_ns - self.stamps_ns[i - 1] else i - 1

    def load(self, i: int) -> np.ndarray:
        """Decode frame ``i``: thermal -> (H, W) uint16 raw counts; rgb -> (H, W, 3) uint8 in RGB order
        (read-only when kept, :meth:`keep_decoded`)."""
        kept = self._decoded.get(i)
        if kept is not None:
            return kept
        img = self._decode(i)
        if self._decoded_bytes + img.nbytes <= self._decoded_budget:
            img.flags.writeable = False
            self._decoded[i] = img
            self._decoded_bytes += img.nbytes
        return img

    def _decode(self, i: int) -> np.ndarray:
        path = self.files[i]
        csv, where = self.folder / "data.csv", {"line": int(self.lines[i]), "t_ns": int(self.stamps_ns[i])}
        if not path.is_file():
            raise DataError(csv, f"image {path.name} is missing", **where)
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise DataError(csv, f"image {path}: corrupt or unreadable", **where)
        if self.kind == "thermal":
            if img.dtype != np.uint16:
                raise DataError(csv, f"image {path}: thermal frames must be 16-bit raw counts, got {img.dtype}",
                                **where)
            if img.ndim != 2:
                raise DataError(csv, f"image {path}: thermal frames must have 1 channel, got {img.shape[2]}", **where)
        else:
            if img.dtype != np.uint8:
                raise DataError(csv, f"image {path}: RGB frames must be 8-bit, got {img.dtype}", **where)
            if img.ndim != 3 or img.shape[2] != 3:
                raise DataError(csv, f"image {path}: RGB frames must have 3 channels, got shape {img.shape}", **where)
        if self.shape is not None and img.shape[:2] != tuple(self.shape):
            raise DataError(csv, f"image {path}: frame is {img.shape[1]}x{img.shape[0]} px, sequence.yaml says "
                            f"{self.shape[1]}x{self.shape[0]}", **where)
        return img if self.kind == "thermal" else cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def read_image_csv(folder: Path, kind: Literal["thermal", "rgb"], findings: list[Finding]) -> ImageStream:
    """Parse ``<stream>/data.csv``; filenames must stay inside ``<stream>/data/``. Frames whose file is
    missing are kept (``load`` raises for them) and reported as one ``error`` finding."""
    csv = folder / "data.csv"
    if not csv.is_file():
        raise DataError(csv, "file not found")
    data_dir = (folder / "data").resolve()
    stamps, files, lines = [], [], []
    for lineno, raw in enumerate(csv.read_text(encoding="utf-8-sig", errors="replace").splitlines(), start=1):
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        parts = [p.strip() for p in s.split(",")]
        if len(parts) != 2:
            raise DataError(csv, f"expected 2 columns 'timestamp,filename', got {len(parts)}", line=lineno)
        try:
            t = int(parts[0])
        except ValueError:
            raise DataError(csv, f"bad timestamp {parts[0]!r}", line=lineno) from None
        name = parts[1]
        candidate = (data_dir / name).resolve()
        if not name or Path(name).is_absolute() or not candidate.is_relative_to(data_dir):
            raise DataError(csv, f"filename {name!r} points outside {folder.name}/data/", line=lineno, t_ns=t)
        if stamps and t <= stamps[-1]:
            kind_ = "duplicate" if t == stamps[-1] else "non-monotonic"
            raise DataError(csv, f"{kind_} timestamp {t} after {stamps[-1]}", line=lineno, t_ns=t)
        stamps.append(t)
        files.append(candidate)
        lines.append(lineno)
    if not stamps:
        raise DataError(csv, "empty stream: no frames")
    missing = [k for k, f in enumerate(files) if not f.is_file()]
    if missing:
        k = missing[0]
        findings.append(Finding("error", csv, f"{len(missing)} image file(s) missing, first {files[k].name}", lines[k],
                                stamps[k]))
    return ImageStream(folder, np.array(stamps, dtype=np.int64), files, np.array(lines), kind)


class Sequence:
    """One sequence folder. Use ``Sequence.open(path)``.

    Attributes:
        root: the folder.
        name, platform, tags: from ``sequence.yaml``.
        sensors: typed sensor descriptions.
        thermal, rgb: ``ImageStream`` (rgb may be None).
        imu, foot_imu: ``ImuData`` (foot_imu may be None).
        wheel: ``WheelData`` or None.
        groundtruth: ``Trajectory`` of ``T_world_body`` or None.
        truth: simulator-only facts (dict) or None. Estimators must never read it.
        findings: repairs, warnings and errors found while opening.
        dropped: the rows that were read but not used (see ``input_events``).
    """

    def __init__(self) -> None:  # populated by open()
        self.root: Path
        self.sensors: Sensors
        self.findings: list[Finding] = []
        self.dropped: list[DroppedRows] = []

    @classmethod
    def open(cls, path: str | Path) -> Sequence:
        root = Path(path)
        yml = root / "sequence.yaml"
        if not yml.is_file():
            raise DataError(yml, "not a sequence folder: sequence.yaml not found")
        text = yml.read_text(encoding="utf-8-sig")
        try:
            meta = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            line = getattr(getattr(exc, "problem_mark", None), "line", None)
            raise DataError(yml, f"invalid YAML: {exc}", line=None if line is None else line + 1) from None
        if not isinstance(meta, dict):
            raise DataError(yml, "top level must be a mapping")
        seq = cls()
        seq.root = root
        seq.meta = meta
        seq.name = str(meta.get("name", root.name))
        seq.platform = str(meta.get("platform", "handheld"))
        if seq.platform not in ("handheld", "robot"):
            raise DataError(yml, f"platform must be 'handheld' or 'robot', got {seq.platform!r}")
        seq.tags = list(meta.get("tags", []) or [])
        try:
            seq.sensors = sensors_from_dict(meta.get("sensors"), str(yml))
        except SensorFieldError as exc:
            raise DataError(yml, exc.message, line=yaml_line(text, ("sensors", *exc.keys))) from None
        except ConfigError as exc:
            raise DataError(yml, str(exc).removeprefix(f"{yml}: ")) from None
        seq.truth = meta.get("truth")

        seq.thermal = read_image_csv(root / "thermal", "thermal", seq.findings)
        seq.rgb = read_image_csv(root / "rgb", "rgb", seq.findings) if (root / "rgb").exists() else None
        seq.imu = seq._read_imu(root / "imu" / "data.csv", seq.sensors.imu)
        seq.foot_imu = None
        if (root / "foot_imu").exists():
            seq.foot_imu = seq._read_imu(root / "foot_imu" / "data.csv", seq.sensors.foot_imu or seq.sensors.imu)
        seq.wheel = None
        if (root / "wheel").exists():
            p = root / "wheel" / "data.csv"
            st, val, ln = read_numeric_csv(p, 3, seq.findings, dropped=seq.dropped)
            rate = seq.sensors.wheel.rate_hz if seq.sensors.wheel else 50.0
            _check_gaps(p, st, ln, rate, seq.findings, None)
            seq.wheel = WheelData(st, val[:, 0], val[:, 1])
        gt = root / "groundtruth.tum"
        seq.groundtruth = read_tum(gt) if gt.is_file() else None
        for name in ("thermal", "rgb"):
            stream = getattr(seq, name)
            cam = getattr(seq.sensors, name)
            if stream is not None:
                if cam is None:
                    raise DataError(yml, f"stream {name}/ exists but sensors.{name} is missing")
                stream.shape = (cam.height, cam.width)
                _check_gaps(stream.folder / "data.csv", stream.stamps_ns, stream.lines, cam.rate_hz, seq.findings, None)
        return seq

    def _read_imu(self, path: Path, sensor: ImuSensor) -> ImuData:
        st, val, ln = read_numeric_csv(path, 7, self.findings, dropped=self.dropped)
        beyond = imu_range_check(path, st, ln, val[:, 0:3], val[:, 3:6], sensor, self.findings)
        if beyond.any():
            self.dropped.append(DroppedRows(path.parent.name, "beyond the sensor range", st[beyond], ln[beyond]))
            st, val, ln = st[~beyond], val[~beyond], ln[~beyond]
            if len(st) == 0:
                raise DataError(path, "empty stream: every sample is beyond the sensor range")
        gaps = _check_gaps(path, st, ln, sensor.rate_hz, self.findings, LONG_IMU_GAP_S)
        return ImuData(st, val[:, 0:3].copy(), val[:, 3:6].copy(), gaps)

    def input_events(self) -> list[RunEvent]:
        """What every run of this sequence must record about its input, in time order: the dropped rows
        (``imu_samples_dropped`` / ``wheel_samples_dropped``, one per run of consecutive lines) and the IMU
        holes longer than ``LONG_IMU_GAP_S`` (``imu_gap``). Times are the stream's own stamps, s."""
        out: list[RunEvent] = []
        for d in self.dropped:
            kind = EventType.WHEEL_SAMPLES_DROPPED if d.stream == "wheel" else EventType.IMU_SAMPLES_DROPPED
            for a, b, n in d.runs():
                t0, t1 = ns_to_s(int(d.stamps_ns[a])), ns_to_s(int(d.stamps_ns[b]))
                out.append(event(kind, t0, t1 if n > 1 else None,
                                 f"{self.root / d.stream / 'data.csv'}:{int(d.lines[a])}",
                                 stream=d.stream, samples=n, reason=d.reason))
        for stream in ("imu", "foot_imu"):
            data = getattr(self, stream)
            if data is None:
                continue
            for a, b in data.gaps:
                if b - a > LONG_IMU_GAP_S * 1e9:
                    out.append(event(EventType.IMU_GAP, ns_to_s(a), ns_to_s(b), stream=stream,
                                     duration_s=ns_to_s(b - a)))
        return sorted(out, key=lambda e: e.t_s)

    # --------------------------------------------------------------------------- access
    def imu_between(self, t0_ns: int, t1_ns: int) -> ImuData:
        """Body-IMU samples with ``t0_ns <= t <= t1_ns``, chronological."""
        return self.imu.between(t0_ns, t1_ns)

    def thermal_at(self, t_ns: int) -> np.ndarray:
        """Thermal frame nearest to ``t_ns`` (raw uint16 counts)."""
        return self.thermal.load(self.thermal.index_at(t_ns))

    @property
    def duration_s(self) -> float:
        """Span of the thermal stream, s."""
        return float(ns_to_s(int(self.thermal.stamps_ns[-1] - self.thermal.stamps_ns[0])))

    def groundtruth_or_raise(self) -> Trajectory:
        """Ground truth, or a ``DataError`` saying it is missing."""
        if self.groundtruth is None:
            raise DataError(self.root / "groundtruth.tum", "this sequence has no ground truth")
        return self.groundtruth
