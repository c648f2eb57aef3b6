"""Import dataset folders into the sequence format.

Two layouts:

* ``euroc``: ``ROOT/mav0/<cam>/{sensor.yaml,data.csv,data/<ns>.png}``, ``imu0/{sensor.yaml,data.csv}``
  and optionally ``state_groundtruth_estimate0/{sensor.yaml,data.csv}`` (quaternion w first).
  ``T_BS`` of every sensor is re-expressed relative to the IMU, which is the body frame here.
* ``png``: a folder of 16-bit (or 8-bit) thermal PNGs with a timestamp file (MS2, ViViD, STheReO
  exports), plus an IMU CSV in the EuRoC column order.

Ground truth may also come from ``--gt``: TUM (``t tx ty tz qx qy qz qw``, s) or EuRoC CSV
(``ns, p_x, p_y, p_z, q_w, q_x, q_y, q_z, ...``).
"""
from __future__ import annotations

from decimal import Decimal
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import yaml

from hybrid_tio.core.conventions import R_from_quat_xyzw, inv_T, make_T
from hybrid_tio.core.errors import DataError
from hybrid_tio.core.sequence import Finding, Sequence, read_image_csv, read_numeric_csv
from hybrid_tio.core.trajectory import Trajectory, read_tum
from hybrid_tio.core.writer import SequenceWriter
from hybrid_tio.importers.common import (
    ImportReport,
    build_sensors,
    default_camera,
    default_imu,
    gt_extrinsic,
    import_target,
    load_sensor_overrides,
    measured_rate,
    sort_unique,
    thermal_counts,
)

Layout = Literal["auto", "euroc", "png"]
StampUnit = Literal["auto", "ns", "us", "s"]
_UNIT_NS = {"ns": 1, "us": 1_000, "s": 1_000_000_000}


def read_euroc_yaml(path: Path) -> dict:
    """A EuRoC ``sensor.yaml`` (its OpenCV ``%YAML:1.0`` directive line is skipped)."""
    if not path.is_file():
        return {}
    text = "\n".join(line for line in path.read_text(encoding="utf-8-sig").splitlines() if not line.startswith("%"))
    try:
        d = yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        raise DataError(path, f"invalid YAML: {exc}") from None
    if not isinstance(d, dict):
        raise DataError(path, "top level must be a mapping")
    return d


def euroc_T_BS(meta: dict, path: Path) -> np.ndarray:
    """``T_BS`` (pose of the sensor in EuRoC's body frame B) from a sensor.yaml mapping; identity if absent."""
    if "T_BS" not in meta:
        return np.eye(4)
    T = meta["T_BS"]
    data = T.get("data") if isinstance(T, dict) else T
    try:
        M = np.asarray(data, dtype=np.float64).reshape(4, 4)
    except (TypeError, ValueError):
        raise DataError(path, "T_BS must hold 16 numbers") from None
    return M


def read_euroc_groundtruth(path: Path) -> Trajectory:
    """EuRoC ``state_groundtruth_estimate0/data.csv``: ns, position (m), quaternion w, x, y, z (extra columns
    ignored)."""
    findings: list[Finding] = []
    st, val, ln = read_numeric_csv(path, 8, findings, extra_cols_ok=True)
    if any(f.level == "error" for f in findings):
        raise DataError(path, findings[0].message, line=findings[0].line)
    q = val[:, [4, 5, 6, 3]]  # xyzw
    n = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(np.abs(n - 1.0) > 1e-3)
    if len(bad):
        raise DataError(path, f"quaternion norm {n[bad[0]]:.4f} is not 1", line=int(ln[bad[0]]), t_ns=int(st[bad[0]]))
    return Trajectory(st / 1e9, make_T(R_from_quat_xyzw(q), val[:, 0:3]))


def read_groundtruth(path: Path) -> Trajectory:
    """TUM (whitespace, 8 columns, s) or EuRoC CSV (commas, ns, w-first quaternion), by content."""
    if not path.is_file():
        raise DataError(path, "file not found")
    first = next((ln for ln in path.read_text(encoding="utf-8-sig", errors="replace").splitlines()
                  if ln.strip() and not ln.lstrip().startswith("#")), "")
    return read_euroc_groundtruth(path) if "," in first and len(first.split(",")) >= 8 else read_tum(path)


def read_stamps(path: Path, unit: StampUnit) -> tuple[np.ndarray, list[str] | None, np.ndarray]:
    """Timestamp file: one stamp per line, or ``stamp filename`` / ``stamp,filename``. Returns stamps in
    ns, filenames (None for a bare list) and line numbers. ``auto`` unit: values >= 1e17 are ns,
    >= 1e14 us, else s (epoch times; give the unit for relative stamps)."""
    if not path.is_file():
        raise DataError(path, "file not found")
    raw, names, lines = [], [], []
    for lineno, line in enumerate(path.read_text(encoding="utf-8-sig", errors="replace").splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.replace(",", " ").split()
        if len(parts) > 2:
            raise DataError(path, f"expected 'stamp' or 'stamp filename', got {len(parts)} fields", line=lineno)
        try:
            ok = np.isfinite(float(parts[0]))
        except ValueError:
            ok = False
        if not ok:
            raise DataError(path, f"bad timestamp {parts[0]!r}", line=lineno)
        raw.append(parts[0])
        names.append(parts[1] if len(parts) == 2 else None)
        lines.append(lineno)
    if not raw:
        raise DataError(path, "empty stream: no timestamps")
    if any(n is None for n in names) and any(n is not None for n in names):
        raise DataError(path, "mixes lines with and without a filename")
    if unit == "auto":
        big = float(raw[0])
        unit = "ns" if big >= 1e17 else "us" if big >= 1e14 else "s"
    if unit == "s":  # exact decimal arithmetic: float64 cannot hold epoch ns
        stamps = np.array([int((Decimal(r) * 1_000_000_000).to_integral_value()) for r in raw], dtype=np.int64)
    else:
        try:
            stamps = np.array([int(r) * _UNIT_NS[unit] for r in raw], dtype=np.int64)
        except ValueError:
            raise DataError(path, f"stamps in {unit} must be integers") from None
    return stamps, (None if names[0] is None else names), np.array(lines)


def _read_image(path: Path, where: Path, line: int, t_ns: int) -> np.ndarray:
    if not path.is_file():
        raise DataError(where, f"image {path.name} is missing", line=line, t_ns=t_ns)
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise DataError(path, "corrupt or unreadable image", line=line, t_ns=t_ns)
    return img


def _rgb_from_bgr(img: np.ndarray, where: Path, t_ns: int, report: ImportReport) -> np.ndarray:
    if img.dtype != np.uint8:
        raise DataError(where, f"RGB frames must be 8-bit, got {img.dtype}", t_ns=t_ns)
    if img.ndim == 2:
        msg = "grayscale frames on the rgb stream replicated to 3 channels"
        if msg not in report.warnings:
            report.warnings.append(msg)
        return np.repeat(img[:, :, None], 3, axis=2)
    if img.shape[2] == 4:
        img = img[:, :, :3]
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


class _Frames:
    """Copies frames into the writer, checking that their size stays fixed."""

    def __init__(self, writer: SequenceWriter, report: ImportReport):
        self.w, self.report, self.shapes = writer, report, {}

    def add(self, stream: str, t_ns: int, img: np.ndarray, where: Path, line: int) -> None:
        if stream == "thermal":
            img = thermal_counts(img, str(where), t_ns, self.report)
        else:
            img = _rgb_from_bgr(img, where, t_ns, self.report)
        if self.shapes.setdefault(stream, img.shape[:2]) != img.shape[:2]:
            raise DataError(where, f"frame size {img.shape[1]}x{img.shape[0]} differs from the first frame's",
                            line=line, t_ns=t_ns)
        self.w.add_frame(stream, t_ns, img)


def _euroc_root(src: Path) -> Path:
    return src / "mav0" if (src / "mav0").is_dir() else src


def import_folder(src: str | Path, out: str | Path, *, layout: Layout = "auto", thermal_cam: str = "cam0",
                  rgb_cam: str | None = None, stamps: str | Path | None = None, stamp_unit: StampUnit = "auto",
                  imu_csv: str | Path | None = None, gt: str | Path | None = None,
                  sensors_yaml: str | Path | None = None, name: str | None = None, platform: str = "handheld",
                  force: bool = False) -> ImportReport:
    """Convert a EuRoC-style folder or a PNG folder with a timestamp file into the sequence ``out``. The
    sequence is built beside ``out`` and replaces it only on success; a non-empty ``out`` needs ``force``.

    ``layout="auto"`` picks ``euroc`` when ``src`` (or ``src/mav0``) has ``imu0/``, else ``png``.
    Raises ``DataError`` naming the file and line for missing or bad input.
    """
    src, out = Path(src), Path(out)
    if not src.is_dir():
        raise DataError(src, "source folder not found")
    if layout == "auto":
        layout = "euroc" if (_euroc_root(src) / "imu0").is_dir() else "png"
    overrides = load_sensor_overrides(Path(sensors_yaml) if sensors_yaml else None)
    report = ImportReport(out)
    with import_target(out, force) as stage:
        w = SequenceWriter(stage, name=name or src.name, platform=platform, sensors=None)
        frames = _Frames(w, report)
        measured: dict[str, dict] = {}
        gt_traj: Trajectory | None = None
        T_B_imu = np.eye(4)  # EuRoC body B -> our body (the IMU)

        if layout == "euroc":
            root = _euroc_root(src)
            imu_meta = read_euroc_yaml(root / "imu0" / "sensor.yaml")
            T_B_imu = euroc_T_BS(imu_meta, root / "imu0" / "sensor.yaml")
            imu_path = Path(imu_csv) if imu_csv else root / "imu0" / "data.csv"
            cams = [("thermal", thermal_cam)] + ([("rgb", rgb_cam)] if rgb_cam else [])
            for stream, cam in cams:
                folder = root / cam
                ystream = read_image_csv(folder, stream, [])
                for t, f, ln in zip(ystream.stamps_ns, ystream.files, ystream.lines):
                    frames.add(stream, int(t), _read_image(f, folder / "data.csv", int(ln), int(t)), f, int(ln))
                meta = read_euroc_yaml(folder / "sensor.yaml")
                h, wd = frames.shapes[stream]
                cam_d = default_camera(stream, wd, h, measured_rate(ystream.stamps_ns))
                if "intrinsics" in meta:
                    cam_d["intrinsics"] = [float(x) for x in meta["intrinsics"]]
                    cam_d["_defaulted"].remove("intrinsics")
                if "T_BS" in meta:
                    cam_d["T_body_sensor"] = (inv_T(T_B_imu) @ euroc_T_BS(meta, folder / "sensor.yaml")).tolist()
                    cam_d["_defaulted"].remove("T_body_sensor")
                if meta.get("distortion_coefficients") and any(float(c) != 0 for c in meta["distortion_coefficients"]):
                    report.warnings.append(f"{cam}: lens distortion {meta['distortion_coefficients']} is not applied "
                                           "(frames copied as recorded)")
                measured[stream] = cam_d
                report.counts[stream] = len(ystream)
            gt_dir = root / "state_groundtruth_estimate0"
            if gt is None and (gt_dir / "data.csv").is_file():
                T_B_S = euroc_T_BS(read_euroc_yaml(gt_dir / "sensor.yaml"), gt_dir / "sensor.yaml")
                g = read_euroc_groundtruth(gt_dir / "data.csv")
                gt_traj = Trajectory(g.stamps_s, g.poses @ inv_T(T_B_S) @ T_B_imu)  # T_R_S S_B B_imu
        else:
            if stamps is None or imu_csv is None:
                raise DataError(src, "a PNG folder needs --stamps (timestamp file) and --imu (EuRoC-style IMU CSV)")
            stamps = Path(stamps)
            t_ns, names, lines = read_stamps(stamps, stamp_unit)
            files = sorted(src.glob("*.png"))
            if names is None:
                if len(files) != len(t_ns):
                    raise DataError(stamps, f"{len(t_ns)} timestamps for {len(files)} PNG files in {src}")
            else:
                files = []
                for n, ln in zip(names, lines):
                    f = (src / n).resolve()
                    if not f.is_relative_to(src.resolve()):
                        raise DataError(stamps, f"filename {n!r} points outside {src}", line=int(ln))
                    files.append(f)
            order = sort_unique(t_ns, "thermal", report)
            for k in order:
                frames.add("thermal", int(t_ns[k]), _read_image(files[k], stamps, int(lines[k]), int(t_ns[k])),
                           files[k], int(lines[k]))
            h, wd = frames.shapes["thermal"]
            measured["thermal"] = default_camera("thermal", wd, h, measured_rate(t_ns[order]))
            report.counts["thermal"] = len(order)
            imu_meta = {}
            imu_path = Path(imu_csv)

        findings: list[Finding] = []
        st, val, _ = read_numeric_csv(imu_path, 7, findings)
        for f in findings:
            if f.level == "error":
                raise DataError(f.path, f.message, line=f.line, t_ns=f.t_ns)
            report.repairs.append(str(f))
        w.write_imu("imu", st, val[:, 0:3], val[:, 3:6])
        imu_d = default_imu(measured_rate(st))
        for ours, theirs in (("gyro_noise_density", "gyroscope_noise_density"),
                             ("gyro_random_walk", "gyroscope_random_walk"),
                             ("accel_noise_density", "accelerometer_noise_density"),
                             ("accel_random_walk", "accelerometer_random_walk")):
            if theirs in imu_meta:
                imu_d[ours] = float(imu_meta[theirs])
                imu_d["_defaulted"].remove(ours)
        measured["imu"] = imu_d
        report.counts["imu"] = len(st)

        if gt is not None:
            gt_traj = read_groundtruth(Path(gt))
        T_gt_body = gt_extrinsic(overrides, str(sensors_yaml), report, gt is not None)
        if gt_traj is not None:
            w.write_groundtruth(Trajectory(gt_traj.stamps_s, gt_traj.poses @ T_gt_body))
            report.counts["groundtruth"] = len(gt_traj)
        sensors = build_sensors(measured, overrides, str(sensors_yaml or src), report)
        w.close(tags=["imported", layout], sensors=sensors, extra={"source": {"kind": layout, "path": str(src)}})
        Sequence.open(stage)  # the result must read back
    return report
