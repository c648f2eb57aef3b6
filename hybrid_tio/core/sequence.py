"""Lazy reader of the on-disk sequence format (``docs/format.md``).

Opening a sequence parses the CSVs and ``sequence.yaml`` (fast) but decodes no image; images
are decoded on access. Structural faults raise ``DataError`` naming the file and line; safe
repairs (dropped duplicate IMU rows, dropped NaN rows) and suspicious data (gaps) are kept as
``Finding`` records so that ``validate`` can report them and estimators can react.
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
from hybrid_tio.core.sensors import Sensors, sensors_from_dict
from hybrid_tio.core.trajectory import Trajectory, read_tum

IMU_HEADER = "#timestamp [ns],w_x [rad s^-1],w_y [rad s^-1],w_z [rad s^-1],a_x [m s^-2],a_y [m s^-2],a_z [m s^-2]"
IMAGE_HEADER = "#timestamp [ns],filename"
WHEEL_HEADER = "#timestamp [ns],v [m s^-1],omega [rad s^-1]"

GAP_FACTOR = 2.5
"""A stream gap is any interval longer than this many nominal periods."""
LONG_IMU_GAP_S = 0.5
"""IMU gaps longer than this (s) are errors for ``validate``; estimators cut the IMU chain there."""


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


def read_numeric_csv(path: Path, ncols: int, findings: list[Finding], *, extra_cols_ok: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Parse ``#timestamp [ns],...`` rows (EuRoC/ASL style). Returns (stamps_ns int64, values (N, ncols-1),
    line numbers). With ``extra_cols_ok`` rows may carry more columns (ignored). NaN rows are dropped
    and identical duplicated rows removed, both recorded in ``findings``; other faults raise ``DataError``."""
    if not path.is_file():
        raise DataError(path, "file not found")
    stamps, rows, lines = [], [], []
    with path.open("r", encoding="utf-8", errors="replace") as fh:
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
                vals = [float(p) for p in parts[1:]]
            except ValueError:
                raise DataError(path, f"unparsable row {s[:60]!r}", line=lineno) from None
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
        idx = np.flatnonzero(bad)
        findings.append(Finding("error", path, f"{len(idx)} row(s) with NaN/inf dropped (first shown)", int(ln[idx[0]]), int(st[idx[0]])))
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
        findings.append(Finding("repair", path, f"dropped {len(dup)} duplicated row(s)", int(ln[dup[0]]), int(st[dup[0]])))
        keep = np.ones(len(st), bool)
        keep[dup] = False
        st, val, ln = st[keep], val[keep], ln[keep]
    return st, val, ln


def _check_gaps(path: Path, stamps: np.ndarray, lines: np.ndarray, rate_hz: float, findings: list[Finding], long_s: float | None) -> list[tuple[int, int]]:
    """Record gaps longer than ``GAP_FACTOR`` periods; returns [(t_before_ns, t_after_ns)]."""
    if len(stamps) < 2:
        return []
    period = 1e9 / rate_hz
    d = np.diff(stamps)
    gaps = []
    for i in np.flatnonzero(d > GAP_FACTOR * period):
        g = int(d[i])
        level = "error" if long_s is not None and g > long_s * 1e9 else "warning"
        findings.append(Finding(level, path, f"gap of {g / 1e9:.3f} s ({g / period:.0f} periods)", int(lines[i + 1]), int(stamps[i + 1])))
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

    def between(self, t0_ns: int, t1_ns: int) -> "ImuData":
        """Samples with ``t0_ns <= t <= t1_ns``, chronological (the caller resamples if needed)."""
        i0 = int(np.searchsorted(self.stamps_ns, t0_ns, side="left"))
        i1 = int(np.searchsorted(self.stamps_ns, t1_ns, side="right"))
        return ImuData(self.stamps_ns[i0:i1], self.gyro[i0:i1], self.accel[i0:i1])

    def resample(self, t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Linear interpolation of gyro and accel at ``t_ns`` (clamped at the ends)."""
        ts = self.stamps_ns.astype(np.float64)
        tq = np.asarray(t_ns, dtype=np.float64)
        g = np.stack([np.interp(tq, ts, self.gyro[:, k]) for k in range(3)], axis=1)
        a = np.stack([np.interp(tq, ts, self.accel[:, k]) for k in range(3)], axis=1)
        return g, a


@dataclass
class WheelData:
    """Wheel odometry: forward speed ``v`` (m s^-1) and yaw rate ``omega`` (rad s^-1) of the base."""

    stamps_ns: np.ndarray
    v: np.ndarray
    omega: np.ndarray


class ImageStream:
    """Time-indexed, lazily decoded frames of one camera."""

    def __init__(self, folder: Path, stamps_ns: np.ndarray, files: list[Path], lines: np.ndarray, kind: Literal["thermal", "rgb"],
                 shape: tuple[int, int] | None = None):
        self.folder = folder
        self.stamps_ns = stamps_ns
        self.files = files
        self.lines = lines
        self.kind = kind
        self.shape = shape
        """Expected (height, width) in px from ``sequence.yaml``; None = not checked."""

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
        """Decode frame ``i``: thermal -> (H, W) uint16 raw counts; rgb -> (H, W, 3) uint8 in RGB order."""
        path = self.files[i]
        where = dict(line=int(self.lines[i]), t_ns=int(self.stamps_ns[i]))
        csv = self.folder / "data.csv"
        if not path.is_file():
            raise DataError(csv, f"image {path.name} is missing", **where)
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise DataError(path, "corrupt or unreadable image", **where)
        if self.kind == "thermal":
            if img.dtype != np.uint16:
                raise DataError(path, f"thermal frames must be 16-bit raw counts, got {img.dtype}", **where)
            if img.ndim != 2:
                raise DataError(path, f"thermal frames must have 1 channel, got {img.shape[2]}", **where)
        else:
            if img.dtype != np.uint8:
                raise DataError(path, f"RGB frames must be 8-bit, got {img.dtype}", **where)
            if img.ndim != 3 or img.shape[2] != 3:
                raise DataError(path, f"RGB frames must have 3 channels, got shape {img.shape}", **where)
        if self.shape is not None and img.shape[:2] != tuple(self.shape):
            raise DataError(path, f"frame is {img.shape[1]}x{img.shape[0]} px, sequence.yaml says {self.shape[1]}x{self.shape[0]}", **where)
        return img if self.kind == "thermal" else cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def read_image_csv(folder: Path, kind: Literal["thermal", "rgb"], findings: list[Finding]) -> ImageStream:
    """Parse ``<stream>/data.csv``; filenames must stay inside ``<stream>/data/``. Frames whose file is
    missing are kept (``load`` raises for them) and reported as one ``error`` finding."""
    csv = folder / "data.csv"
    if not csv.is_file():
        raise DataError(csv, "file not found")
    data_dir = (folder / "data").resolve()
    stamps, files, lines = [], [], []
    for lineno, raw in enumerate(csv.read_text(encoding="utf-8", errors="replace").splitlines(), start=1):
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
        findings.append(Finding("error", csv, f"{len(missing)} image file(s) missing, first {files[k].name}", lines[k], stamps[k]))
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
    """

    def __init__(self) -> None:  # populated by open()
        self.root: Path
        self.sensors: Sensors
        self.findings: list[Finding] = []

    @classmethod
    def open(cls, path: str | Path) -> "Sequence":
        root = Path(path)
        yml = root / "sequence.yaml"
        if not yml.is_file():
            raise DataError(yml, "not a sequence folder: sequence.yaml not found")
        try:
            meta = yaml.safe_load(yml.read_text(encoding="utf-8"))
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
        except ConfigError as exc:
            raise DataError(yml, str(exc).removeprefix(f"{yml}: ")) from None
        seq.truth = meta.get("truth")

        seq.thermal = read_image_csv(root / "thermal", "thermal", seq.findings)
        seq.rgb = read_image_csv(root / "rgb", "rgb", seq.findings) if (root / "rgb").exists() else None
        seq.imu = seq._read_imu(root / "imu" / "data.csv", seq.sensors.imu.rate_hz)
        seq.foot_imu = None
        if (root / "foot_imu").exists():
            rate = seq.sensors.foot_imu.rate_hz if seq.sensors.foot_imu else seq.sensors.imu.rate_hz
            seq.foot_imu = seq._read_imu(root / "foot_imu" / "data.csv", rate)
        seq.wheel = None
        if (root / "wheel").exists():
            p = root / "wheel" / "data.csv"
            st, val, ln = read_numeric_csv(p, 3, seq.findings)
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

    def _read_imu(self, path: Path, rate_hz: float) -> ImuData:
        st, val, ln = read_numeric_csv(path, 7, self.findings)
        gaps = _check_gaps(path, st, ln, rate_hz, self.findings, LONG_IMU_GAP_S)
        return ImuData(st, val[:, 0:3].copy(), val[:, 3:6].copy(), gaps)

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
