"""Pieces shared by the importers: sensor metadata (user YAML over documented defaults), stream
bookkeeping (sorting, duplicate stamps) and the import report.

Real recordings rarely carry intrinsics, noise densities or extrinsics. The importer takes them from
``--sensors YAML`` (the layout of ``sensors:`` in ``sequence.yaml``, any subset of fields) and
falls back to the defaults below, each of which is reported as a warning.
"""
from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from hybrid_tio.core import atomic
from hybrid_tio.core.errors import ConfigError, DataError
from hybrid_tio.core.sensors import Sensors, sensors_from_dict

DEFAULT_HFOV_DEG = {"thermal": 50.0, "rgb": 69.0}
"""Horizontal field of view (deg) of the default pinhole intrinsics (FLIR Boson 50 deg lens; RealSense
D435 colour), principal point at the image centre, square pixels."""
DEFAULT_IMU = {"gyro_noise_density": 1.75e-4, "gyro_random_walk": 2.0e-5,
               "accel_noise_density": 1.2e-3, "accel_random_walk": 2.0e-4}
"""Xsens MTi-1-class IMU (the paper's IMU): rad s^-1 Hz^-1/2, rad s^-2 Hz^-1/2, m s^-2 Hz^-1/2, m s^-3 Hz^-1/2."""
DEFAULT_RADIOMETRY = {"counts_per_kelvin": 50.0, "offset_counts": 16384.0, "reference_kelvin": 293.15}
"""Linear counts <-> kelvin (about a FLIR A65/Boson near room temperature)."""


@dataclass
class ImportReport:
    """What an importer did: the sequence written, per-stream counts, defaults used, safe repairs."""

    out: Path
    counts: dict[str, int] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    repairs: list[str] = field(default_factory=list)

    def format_text(self) -> str:
        streams = ", ".join(f"{k} {v}" for k, v in self.counts.items())
        return f"wrote {self.out}: {streams}" + "".join(f"\n  repaired: {r}" for r in self.repairs)


@contextlib.contextmanager
def import_target(out: Path, force: bool) -> Iterator[Path]:
    """The folder an importer writes into: a staging folder beside ``out`` that replaces ``out`` only
    when the import has succeeded, so a failed import leaves ``out`` as it was (and creates nothing).

    Raises ``ConfigError`` before any work when ``out`` is a file, is a non-empty folder and ``force``
    is not set (an import never deletes data it did not write without ``--force``), or cannot be written."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise ConfigError(f"{out}: folder exists and is not empty; pass --force to replace it")
    with atomic.created_folders(out.parent), atomic.staged_folder(out) as stage:
        yield stage


def load_sensor_overrides(path: Path | None) -> dict:
    """The user's ``--sensors`` YAML (``yaml.safe_load``): ``{sensors: {...}, T_gt_body: 4x4}`` or just
    the ``sensors`` mapping. Returns ``{}`` when ``path`` is None."""
    if path is None:
        return {}
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "file not found")
    try:
        d = yaml.safe_load(path.read_text(encoding="utf-8-sig")) or {}
    except yaml.YAMLError as exc:
        raise DataError(path, f"invalid YAML: {exc}") from None
    if not isinstance(d, dict):
        raise DataError(path, "top level must be a mapping")
    return d if "sensors" in d or "T_gt_body" in d else {"sensors": d}


def measured_rate(stamps_ns: np.ndarray) -> float:
    """Rate (Hz) from the median sample interval, rounded to 3 significant digits."""
    d = np.diff(np.asarray(stamps_ns, dtype=np.int64))
    if len(d) == 0 or np.median(d) <= 0:
        raise ValueError("need at least two increasing stamps to measure a rate")
    r = 1e9 / float(np.median(d))
    return float(round(r, 2 - int(math.floor(math.log10(r)))))


def default_camera(kind: str, width: int, height: int, rate_hz: float) -> dict:
    """Default camera entry for ``sensors:`` (pinhole from ``DEFAULT_HFOV_DEG``, identity extrinsics)."""
    f = width / (2.0 * math.tan(math.radians(DEFAULT_HFOV_DEG[kind]) / 2.0))
    cam = {"rate_hz": rate_hz, "width": width, "height": height, "intrinsics": [f, f, width / 2.0, height / 2.0],
           "T_body_sensor": np.eye(4).tolist()}
    cam["_defaulted"] = ["intrinsics", "T_body_sensor"]
    if kind == "thermal":
        cam["radiometry"] = dict(DEFAULT_RADIOMETRY)
        cam["_defaulted"].append("radiometry")
    return cam


def build_sensors(measured: dict[str, dict], overrides: dict, where: str, report: ImportReport) -> Sensors:
    """Merge per-sensor fields: user overrides win over ``measured`` (rates, sizes, defaults). Every
    field that the user did not give and that came from a default is listed in ``report.warnings``.

    ``measured`` maps sensor name -> fields, with a ``_defaulted`` list naming the defaulted fields.
    """
    user = overrides.get("sensors") or {}
    if not isinstance(user, dict):
        raise DataError(where, "'sensors' must be a mapping")
    for name in sorted(set(user) - set(measured)):
        report.warnings.append(f"sensors.{name} in --sensors ignored: that stream is not imported")
    merged = {}
    for name, fields in measured.items():
        given = user.get(name) or {}
        defaulted = [k for k in fields.pop("_defaulted", []) if k not in given]
        if defaulted:
            report.warnings.append(f"sensors.{name}: {', '.join(defaulted)} not in the data or --sensors; using "
                                   "defaults (docs/format.md)")
        for k in ("rate_hz", "width", "height"):
            if k in given and k in fields and float(given[k]) != float(fields[k]):
                report.warnings.append(f"sensors.{name}.{k}: --sensors says {given[k]}, the data says {fields[k]}; "
                                       "using --sensors")
        merged[name] = {**fields, **given}
    try:
        return sensors_from_dict(merged, where)
    except ConfigError as exc:
        raise DataError(where, str(exc)) from None


def default_imu(rate_hz: float) -> dict:
    """Default IMU entry: ``DEFAULT_IMU`` noise (the body IMU defines the body frame: identity extrinsics)."""
    return {"rate_hz": rate_hz, **DEFAULT_IMU, "_defaulted": list(DEFAULT_IMU)}


def gt_extrinsic(overrides: dict, where: str, report: ImportReport, have_gt: bool) -> np.ndarray:
    """``T_gt_body``: pose of the body (IMU) frame in the frame the ground truth tracks (default identity)."""
    if "T_gt_body" not in overrides:
        if have_gt:
            report.warnings.append("T_gt_body not in --sensors: ground truth is taken as the pose of the body (IMU) "
                                   "frame")
        return np.eye(4)
    T = np.asarray(overrides["T_gt_body"], dtype=np.float64)
    if T.shape != (4, 4) or not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6):
        raise DataError(where, "T_gt_body must be a rigid 4x4 transform")
    return T


def sort_unique(stamps_ns: np.ndarray, what: str, report: ImportReport) -> np.ndarray:
    """Order that sorts ``stamps_ns`` and drops repeated stamps (first kept); both are reported repairs."""
    stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
    order = np.argsort(stamps_ns, kind="stable")
    if np.any(np.diff(stamps_ns) < 0):
        report.repairs.append(f"{what}: {int(np.sum(np.diff(stamps_ns) < 0))} out-of-order stamp(s) sorted")
    s = stamps_ns[order]
    keep = np.concatenate([[True], np.diff(s) > 0])
    if not keep.all():
        report.repairs.append(f"{what}: {int((~keep).sum())} message(s) with a repeated stamp dropped (first kept)")
    return order[keep]


def thermal_counts(img: np.ndarray, where: str, t_ns: int, report: ImportReport) -> np.ndarray:
    """Thermal frame as (H, W) uint16. 8-bit input (camera AGC, not radiometric) is widened with a warning."""
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if img.ndim != 2:
        raise DataError(where, f"thermal frame must have 1 channel, got shape {img.shape}", t_ns=t_ns)
    if img.dtype == np.uint8:
        msg = "8-bit thermal frames (AGC output, not raw counts) stored as uint16 0..255"
        if msg not in report.warnings:
            report.warnings.append(msg)
        return img.astype(np.uint16)
    if img.dtype != np.uint16:
        raise DataError(where, f"thermal frame must be 8- or 16-bit, got {img.dtype}", t_ns=t_ns)
    return img
