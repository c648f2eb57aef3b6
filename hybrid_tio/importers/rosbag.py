"""Import a ROS1 (``.bag``) or ROS2 (folder) bag into the sequence format, with the pure-Python
``rosbags`` library (no ROS install).

Handles ``sensor_msgs/Image`` (mono16/16UC1, mono8/8UC1, rgb8, bgr8; either endianness; row padding
in ``step``), ``sensor_msgs/Imu``, and ``geometry_msgs/PoseStamped`` or ``nav_msgs/Odometry`` for
ground truth. Every sample is stamped with its message's header stamp, never the bag's receive time.
Frames are written as they are read, so memory stays bounded by the IMU and pose arrays.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hybrid_tio.core.conventions import R_from_quat_xyzw, make_T
from hybrid_tio.core.errors import DataError
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import Trajectory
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

DEFAULT_TOPICS = {"thermal": "/flir_boson/image_raw", "imu": "/imu/data", "rgb": "/camera/color/image_raw",
                  "foot_imu": None, "gt": "/odom"}
"""OdomBeyondVision's topic names. Optional streams (rgb, gt) use theirs only when the bag has it."""
IMAGE_TYPES = {"sensor_msgs/msg/Image"}
IMU_TYPES = {"sensor_msgs/msg/Imu"}
GT_TYPES = {"geometry_msgs/msg/PoseStamped", "nav_msgs/msg/Odometry"}
ENCODINGS: dict[str, tuple[type, int]] = {"mono16": (np.uint16, 1), "16uc1": (np.uint16, 1), "mono8": (np.uint8, 1),
                                          "8uc1": (np.uint8, 1), "rgb8": (np.uint8, 3), "bgr8": (np.uint8, 3)}


def stamp_ns(msg) -> int:
    """Header stamp of a message, int ns."""
    s = msg.header.stamp
    return int(s.sec) * 1_000_000_000 + int(s.nanosec)


def decode_image(msg, where: str) -> np.ndarray:
    """``sensor_msgs/Image`` -> (H, W) uint16/uint8 or (H, W, 3) uint8 RGB, honouring ``step`` and ``is_bigendian``."""
    t = stamp_ns(msg)
    enc = msg.encoding.lower()
    if enc not in ENCODINGS:
        raise DataError(where, f"unsupported image encoding {msg.encoding!r} (supported: {', '.join(ENCODINGS)})",
                        t_ns=t)
    dtype, ch = ENCODINGS[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    row = w * ch * np.dtype(dtype).itemsize
    data = np.asarray(msg.data, dtype=np.uint8)
    if h == 0 or w == 0 or step < row or data.size < h * step:
        raise DataError(where, f"image {w}x{h} {enc} with step {step} needs {h * step} bytes, message has {data.size}",
                        t_ns=t)
    rows = np.ascontiguousarray(data[: h * step].reshape(h, step)[:, :row])
    img = rows.view(np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")).reshape(h, w, ch).astype(dtype)
    if ch == 1:
        return img[:, :, 0]
    return img[:, :, ::-1].copy() if enc == "bgr8" else img


def pose_matrix(msg) -> np.ndarray:
    """4x4 pose of a ``PoseStamped`` or ``Odometry`` message."""
    p = msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose
    q = np.array([p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w], dtype=np.float64)
    n = np.linalg.norm(q)
    if not np.isfinite(n) or n < 1e-6:
        raise ValueError("invalid quaternion")
    return make_T(R_from_quat_xyzw(q / n), np.array([p.position.x, p.position.y, p.position.z], dtype=np.float64))


def _resolve_topics(bag: Path, available: dict[str, str], requested: dict[str, str | None]) -> dict[str, str]:
    """stream -> topic. ``None`` = the default (kept only if present, except for thermal/imu); "none" = skip."""
    out = {}
    for stream, topic in requested.items():
        explicit = topic is not None
        topic = DEFAULT_TOPICS[stream] if topic is None else topic
        if not topic or topic.lower() == "none":
            continue
        if topic not in available:
            if explicit or stream in ("thermal", "imu"):
                listing = ", ".join(f"{k} [{v}]" for k, v in sorted(available.items()))
                raise DataError(bag, f"{stream} topic {topic!r} not in the bag; topics: {listing}")
            continue
        allowed = {"thermal": IMAGE_TYPES, "rgb": IMAGE_TYPES, "imu": IMU_TYPES, "foot_imu": IMU_TYPES,
                   "gt": GT_TYPES}[stream]
        if available[topic] not in allowed:
            expected = " or ".join(sorted(allowed))
            raise DataError(bag, f"{stream} topic {topic!r} has type {available[topic]}, expected {expected}")
        out[stream] = topic
    return out


def import_rosbag(bag: str | Path, out: str | Path, *, thermal_topic: str | None = None, imu_topic: str | None = None,
                  rgb_topic: str | None = None, foot_imu_topic: str | None = None, gt_topic: str | None = None,
                  sensors_yaml: str | Path | None = None, name: str | None = None, platform: str = "handheld",
                  force: bool = False) -> ImportReport:
    """Convert ``bag`` into the sequence folder ``out``. Topics default to ``DEFAULT_TOPICS``. The sequence is
    built beside ``out`` and replaces it only on success; a non-empty ``out`` needs ``force`` (``import_target``).

    Raises ``DataError`` naming the bag (and topic and header stamp) for a missing topic, a wrong
    message type, an unsupported image, an empty stream, or a truncated/corrupt bag.
    """
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    bag, out = Path(bag), Path(out)
    if not bag.exists():
        raise DataError(bag, "bag not found")
    overrides = load_sensor_overrides(Path(sensors_yaml) if sensors_yaml else None)
    report = ImportReport(out)
    with import_target(out, force) as stage:
        w = SequenceWriter(stage, name=name or bag.stem, platform=platform, sensors=None)
        frames: dict[str, list[int]] = {"thermal": [], "rgb": []}  # header stamps in bag order
        seen: dict[str, set[int]] = {"thermal": set(), "rgb": set()}
        repeated = {"thermal": 0, "rgb": 0}
        shapes: dict[str, tuple[int, ...]] = {}
        imu: dict[str, list[tuple]] = {"imu": [], "foot_imu": []}
        gt: list[tuple[int, np.ndarray]] = []
        last_t = None
        try:
            with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
                available = {c.topic: c.msgtype for c in reader.connections}
                topics = _resolve_topics(bag, available, {"thermal": thermal_topic, "imu": imu_topic, "rgb": rgb_topic,
                                                          "foot_imu": foot_imu_topic, "gt": gt_topic})
                stream_of = {t: s for s, t in topics.items()}
                conns = [c for c in reader.connections if c.topic in stream_of]
                for conn, _recv_t, raw in reader.messages(connections=conns):
                    stream = stream_of[conn.topic]
                    msg = reader.deserialize(raw, conn.msgtype)
                    t = stamp_ns(msg)
                    where = f"{bag} [{conn.topic}]"
                    if t <= 0:
                        raise DataError(where,
                                        "header stamp is 0: the driver did not stamp its messages (receive time is "
                                        "never used)")
                    last_t = t
                    if stream in frames:
                        img = decode_image(msg, where)
                        img = thermal_counts(img, where, t, report) if stream == "thermal" else _rgb(img, where, t)
                        if shapes.setdefault(stream, img.shape) != img.shape:
                            raise DataError(where, f"frame size changed from {shapes[stream]} to {img.shape}", t_ns=t)
                        if t in seen[stream]:
                            repeated[stream] += 1
                            continue
                        w.add_frame(stream, t, img)
                        frames[stream].append(t)
                        seen[stream].add(t)
                    elif stream in imu:
                        a, g = msg.linear_acceleration, msg.angular_velocity
                        imu[stream].append((t, g.x, g.y, g.z, a.x, a.y, a.z))
                    else:
                        try:
                            gt.append((t, pose_matrix(msg)))
                        except ValueError as exc:
                            raise DataError(where, str(exc), t_ns=t) from None
        except DataError:
            raise
        except Exception as exc:  # rosbags' readers raise many types on truncated or corrupt input
            after = f"after header stamp {last_t} ns" if last_t is not None else "before any message was read"
            raise DataError(bag,
                            f"cannot read bag (truncated or corrupt?) {after}: {type(exc).__name__}: {exc}") from None

        measured: dict[str, dict] = {}
        for stream in ("thermal", "rgb"):
            if stream in topics:
                st = np.array(frames[stream], dtype=np.int64)
                if len(st) < 2:
                    raise DataError(bag, f"{stream} topic {topics[stream]!r} has {len(st)} image(s); need at least 2")
                if np.any(np.diff(st) < 0):
                    report.repairs.append(f"{stream}: out-of-order frames sorted by header stamp")
                if repeated[stream]:
                    report.repairs.append(f"{stream}: {repeated[stream]} frame(s) with a repeated header stamp "
                                          "dropped (first kept)")
                h, wd = shapes[stream][:2]
                measured[stream] = default_camera(stream, wd, h, measured_rate(np.sort(st)))
                report.counts[stream] = len(st)
        for stream in ("imu", "foot_imu"):
            if stream in topics:
                arr = np.array(imu[stream], dtype=np.float64).reshape(-1, 7)
                if len(arr) < 2:
                    raise DataError(bag,
                                    f"{stream} topic {topics[stream]!r} has {len(arr)} message(s); need at least 2")
                st = np.array([r[0] for r in imu[stream]], dtype=np.int64)
                keep = sort_unique(st, stream, report)
                bad = ~np.all(np.isfinite(arr[keep, 1:]), axis=1)
                if bad.any():
                    raise DataError(f"{bag} [{topics[stream]}]", "NaN/inf in IMU data", t_ns=int(st[keep][bad][0]))
                w.write_imu(stream, st[keep], arr[keep, 1:4], arr[keep, 4:7])
                measured[stream] = default_imu(measured_rate(st[keep]))
                report.counts[stream] = len(keep)
        T_gt_body = gt_extrinsic(overrides, str(sensors_yaml), report, bool(gt))
        if "gt" in topics:
            if not gt:
                raise DataError(bag, f"ground-truth topic {topics['gt']!r} has no messages")
            st = np.array([g[0] for g in gt], dtype=np.int64)
            keep = sort_unique(st, "groundtruth", report)
            poses = np.array([gt[k][1] @ T_gt_body for k in keep])
            w.write_groundtruth(Trajectory(st[keep] / 1e9, poses))
            report.counts["groundtruth"] = len(keep)
        sensors = build_sensors(measured, overrides, str(sensors_yaml or bag), report)
        w.close(tags=["imported", "rosbag"], sensors=sensors,
                extra={"source": {"kind": "rosbag", "path": str(bag), "topics": topics}})
        Sequence.open(stage)  # the result must read back
    return report


def _rgb(img: np.ndarray, where: str, t_ns: int) -> np.ndarray:
    if img.ndim != 3 or img.dtype != np.uint8:
        raise DataError(where, f"RGB topic must carry rgb8 or bgr8 images, got shape {img.shape} {img.dtype}",
                        t_ns=t_ns)
    return img
