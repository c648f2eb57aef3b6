"""Streaming writer of the sequence format: frames go to disk as they come, so memory stays bounded.

Every file is written atomically; ``sequence.yaml`` is written last by ``close()``, so a folder
without it is an unfinished sequence and ``Sequence.open`` refuses it.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import yaml

from hybrid_tio.core import atomic
from hybrid_tio.core.sensors import Sensors, sensors_to_dict
from hybrid_tio.core.sequence import IMAGE_HEADER, IMU_HEADER, WHEEL_HEADER
from hybrid_tio.core.trajectory import Trajectory, write_tum

PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY]
"""Lossless PNG encoding of the frames: Huffman-only deflate and (where OpenCV has the option) the fixed AVG row
filter encode simulated 128x96 frames about 2x faster than zlib level 1 with adaptive filters, and a few % smaller
(``python benchmarks/bench_simulate.py --png-options``)."""
if hasattr(cv2, "IMWRITE_PNG_FILTER"):  # OpenCV >= 4.11
    PNG_PARAMS += [cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_AVG]


class SequenceWriter:
    """Write one sequence folder.

    Usage::

        w = SequenceWriter(out, name="corridor", platform="handheld", sensors=sensors)
        w.add_frame("thermal", t_ns, counts_uint16)
        ...
        w.write_imu("imu", stamps_ns, gyro, accel)
        w.write_groundtruth(traj)
        w.close(tags=[...], truth={...})
    """

    def __init__(self, root: str | Path, *, name: str, platform: str, sensors: Sensors | None):
        self.root = Path(root)
        self.name = name
        self.platform = platform
        self.sensors = sensors
        self._rows: dict[str, dict[int, str]] = {}
        self.root.mkdir(parents=True, exist_ok=True)
        stale = self.root / "sequence.yaml"
        if stale.exists():
            stale.unlink()  # the folder is being rewritten: it is unfinished until close()

    def add_frame(self, stream: str, t_ns: int, image: np.ndarray) -> None:
        """Append one frame: ``thermal`` (H, W) uint16 counts or ``rgb`` (H, W, 3) uint8 RGB."""
        if stream == "thermal" and (image.dtype != np.uint16 or image.ndim != 2):
            raise ValueError("thermal frames must be (H, W) uint16")
        if stream == "rgb" and (image.dtype != np.uint8 or image.ndim != 3):
            raise ValueError("rgb frames must be (H, W, 3) uint8")
        rows = self._rows.setdefault(stream, {})
        if int(t_ns) in rows:
            raise ValueError(f"{stream}: a frame at {int(t_ns)} ns was already added")
        data = self.root / stream / "data"
        data.mkdir(parents=True, exist_ok=True)
        fname = f"{int(t_ns)}.png"
        img = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if stream == "rgb" else image
        ok, buf = cv2.imencode(".png", img, PNG_PARAMS)
        if not ok:
            raise OSError(f"could not encode {stream} frame at {t_ns} ns")
        atomic.write_bytes(data / fname, buf.tobytes())
        rows[int(t_ns)] = fname

    def write_imu(self, stream: str, stamps_ns: np.ndarray, gyro: np.ndarray, accel: np.ndarray) -> None:
        """Write ``imu`` or ``foot_imu``: gyro in rad s^-1, accel (specific force) in m s^-2."""
        arr = np.column_stack([gyro, accel])
        lines = [IMU_HEADER] + [f"{int(t)}," + ",".join(f"{v:.9g}" for v in row) for t, row in zip(stamps_ns, arr)]
        atomic.write_text(self.root / stream / "data.csv", "\n".join(lines) + "\n")

    def write_wheel(self, stamps_ns: np.ndarray, v: np.ndarray, omega: np.ndarray) -> None:
        """Write wheel odometry: forward speed (m s^-1) and yaw rate (rad s^-1)."""
        lines = [WHEEL_HEADER] + [f"{int(t)},{a:.9g},{b:.9g}" for t, a, b in zip(stamps_ns, v, omega)]
        atomic.write_text(self.root / "wheel" / "data.csv", "\n".join(lines) + "\n")

    def write_groundtruth(self, traj: Trajectory) -> None:
        """Write ``groundtruth.tum`` (T_world_body, t in s)."""
        write_tum(self.root / "groundtruth.tum", traj)

    def close(self, *, tags: list[str] | None = None, truth: dict | None = None, extra: dict | None = None,
              sensors: Sensors | None = None) -> Path:
        """Write the image CSVs (rows in time order) and, last, ``sequence.yaml``. ``sensors`` replaces
        the constructor's (importers learn sizes and rates while reading). Returns the sequence folder."""
        if sensors is not None:
            self.sensors = sensors
        if self.sensors is None:
            raise ValueError("SequenceWriter.close: no sensors given")
        for stream, rows in self._rows.items():
            lines = [f"{t},{rows[t]}" for t in sorted(rows)]
            atomic.write_text(self.root / stream / "data.csv", "\n".join([IMAGE_HEADER] + lines) + "\n")
        meta = {"format_version": 1, "name": self.name, "platform": self.platform, "tags": list(tags or []),
                "sensors": sensors_to_dict(self.sensors)}
        if extra:
            meta.update(extra)
        if truth is not None:
            meta["truth"] = truth
        atomic.write_text(self.root / "sequence.yaml", yaml.safe_dump(_plain(meta), sort_keys=False,
                                                                      default_flow_style=None))
        return self.root


def _plain(x):
    """Convert numpy scalars/arrays to YAML-safe Python types."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    return x

