"""Importers: small ROS1/ROS2 bags written with rosbags' writers, EuRoC and PNG folders; exact round
trips of pixels, header stamps, IMU samples and poses; bad input (truncated bag, missing topic)."""
from __future__ import annotations

import numpy as np
import pytest
import yaml
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

from hybrid_tio.core.conventions import R_from_euler, make_T, quat_xyzw_from_R
from hybrid_tio.core.errors import DataError
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.importers.rosbag import decode_image, import_rosbag
from tests.support.cli import run_cli

H, W = 6, 8
T0 = 1_600_000_000_000_000_000  # header stamps, ns
RECV_OFFSET = 37_000_000  # receive time lags the header stamp: the importer must ignore it


def thermal_frame(k: int) -> np.ndarray:
    return (20000 + 97 * k + np.arange(H * W).reshape(H, W) * 13).astype(np.uint16)


def rgb_frame(k: int) -> np.ndarray:
    return ((np.arange(H * W * 3).reshape(H, W, 3) * 7 + k) % 256).astype(np.uint8)


def gt_pose(k: int) -> np.ndarray:
    return make_T(R_from_euler(np.array([0.01 * k, -0.02 * k, 0.1 * k])), np.array([0.1 * k, 0.05 * k, 1.0]))


class BagBuilder:
    """Writes a bag with thermal (mono16, padded rows, chosen endianness), rgb (bgr8), IMU and GT."""

    def __init__(self, ros: int):
        self.ros = ros
        self.ts = get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)
        self.T = self.ts.types

    def header(self, t_ns: int, k: int):
        stamp = self.T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)
        if self.ros == 1:
            return self.T["std_msgs/msg/Header"](seq=k, stamp=stamp, frame_id="f")
        return self.T["std_msgs/msg/Header"](stamp=stamp, frame_id="f")

    def image(self, t_ns, k, img, encoding, bigendian=False, pad=0):
        ch = 1 if img.ndim == 2 else img.shape[2]
        if encoding == "bgr8":
            img = img[:, :, ::-1]
        raw = np.ascontiguousarray(img).astype(img.dtype.newbyteorder(">" if bigendian else "<")).tobytes()
        row = W * ch * img.dtype.itemsize
        rows = [raw[r * row:(r + 1) * row] + b"\xee" * pad for r in range(H)]
        return self.T["sensor_msgs/msg/Image"](header=self.header(t_ns, k), height=H, width=W, encoding=encoding,
                                               is_bigendian=int(bigendian), step=row + pad,
                                               data=np.frombuffer(b"".join(rows), np.uint8))

    def imu(self, t_ns, k):
        V, Q = self.T["geometry_msgs/msg/Vector3"], self.T["geometry_msgs/msg/Quaternion"]
        cov = np.zeros(9)
        ocov = cov.copy()
        ocov[0] = -1.0  # no orientation
        return self.T["sensor_msgs/msg/Imu"](header=self.header(t_ns, k), orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0),
                                             orientation_covariance=ocov,
                                             angular_velocity=V(x=0.001 * k, y=0.0, z=-0.5),
                                             angular_velocity_covariance=cov,
                                             linear_acceleration=V(x=0.0, y=0.1, z=9.8 + 1e-3 * k),
                                             linear_acceleration_covariance=cov)

    def odom(self, t_ns, k):
        T = gt_pose(k)
        q = quat_xyzw_from_R(T[:3, :3])
        P, Pt, Q = (self.T[f"geometry_msgs/msg/{name}"] for name in ("Pose", "Point", "Quaternion"))
        pose = P(position=Pt(x=T[0, 3], y=T[1, 3], z=T[2, 3]), orientation=Q(x=q[0], y=q[1], z=q[2], w=q[3]))
        V, Tw = self.T["geometry_msgs/msg/Vector3"], self.T["geometry_msgs/msg/Twist"]
        return self.T["nav_msgs/msg/Odometry"](
            header=self.header(t_ns, k), child_frame_id="base",
            pose=self.T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
            twist=self.T["geometry_msgs/msg/TwistWithCovariance"](twist=Tw(linear=V(x=0.0, y=0.0, z=0.0),
                                                                           angular=V(x=0.0, y=0.0, z=0.0)),
                                                                  covariance=np.zeros(36)))

    def write(self, path, *, n_frames=5, bigendian=False, pad=4, thermal_encoding="mono16", gt=True, rgb=True,
              disorder=False):
        """``disorder``: frame 2 is sent twice and IMU samples 10 and 11 arrive in swapped order."""
        msgs = []  # (topic, type, recv_ns, msg)
        for k in range(n_frames):
            t = T0 + k * 100_000_000
            img = thermal_frame(k) if thermal_encoding == "mono16" else (thermal_frame(k) % 256).astype(np.uint8)
            msgs.append(("/flir_boson/image_raw", "sensor_msgs/msg/Image", t,
                         self.image(t, k, img, thermal_encoding, bigendian, pad)))
            if rgb:
                msgs.append(("/camera/color/image_raw", "sensor_msgs/msg/Image", t,
                             self.image(t, k, rgb_frame(k), "bgr8", False, 3)))
            if gt:
                msgs.append(("/odom", "nav_msgs/msg/Odometry", t, self.odom(t, k)))
        for k in range(n_frames * 10):
            t = T0 - 20_000_000 + k * 10_000_000
            msgs.append(("/imu/data", "sensor_msgs/msg/Imu", t, self.imu(t, k)))
        msgs.sort(key=lambda m: m[2])
        if disorder:
            dup = next(m for m in msgs if m[0] == "/flir_boson/image_raw" and m[2] == T0 + 200_000_000)
            msgs.append((dup[0], dup[1], T0 + 250_000_000, dup[3]))
            i10 = next(i for i, m in enumerate(msgs) if m[0] == "/imu/data" and m[2] == T0 + 80_000_000)
            i11 = next(i for i, m in enumerate(msgs) if m[0] == "/imu/data" and m[2] == T0 + 90_000_000)
            msgs[i10], msgs[i11] = (*msgs[i10][:3], msgs[i11][3]), (*msgs[i11][:3], msgs[i10][3])
            msgs.sort(key=lambda m: m[2])
        if self.ros == 1:
            writer, ser = Writer1(path), self.ts.serialize_ros1
        else:
            writer, ser = Writer2(path, version=9), self.ts.serialize_cdr
        with writer as wr:
            conns = {}
            for topic, typ, recv, msg in msgs:
                if topic not in conns:
                    conns[topic] = wr.add_connection(topic, typ, typestore=self.ts)
                wr.write(conns[topic], recv + RECV_OFFSET, ser(msg, typ))
        return path


@pytest.mark.parametrize("ros,bigendian", [(1, False), (1, True), (2, False), (2, True)])
def test_rosbag_round_trip(tmp_path, ros, bigendian):
    bag = BagBuilder(ros).write(tmp_path / ("in.bag" if ros == 1 else "in_ros2"), bigendian=bigendian)
    rep = import_rosbag(bag, tmp_path / "seq")
    assert rep.counts == {"thermal": 5, "rgb": 5, "imu": 50, "groundtruth": 5}
    assert any("intrinsics" in w for w in rep.warnings) and any("gyro_noise_density" in w for w in rep.warnings)
    s = Sequence.open(tmp_path / "seq")
    assert s.thermal.stamps_ns.tolist() == [T0 + k * 100_000_000 for k in range(5)]  # header stamps
    for k in range(5):
        np.testing.assert_array_equal(s.thermal.load(k), thermal_frame(k))
        np.testing.assert_array_equal(s.rgb.load(k), rgb_frame(k))
    assert s.imu.stamps_ns[0] == T0 - 20_000_000
    np.testing.assert_allclose(s.imu.gyro[7], [0.007, 0.0, -0.5])
    np.testing.assert_allclose(s.imu.accel[7], [0.0, 0.1, 9.807])
    assert s.sensors.thermal.rate_hz == 10.0 and s.sensors.imu.rate_hz == 100.0
    assert (s.sensors.thermal.width, s.sensors.thermal.height) == (W, H)
    np.testing.assert_allclose(s.groundtruth.poses, np.array([gt_pose(k) for k in range(5)]), atol=1e-6)
    np.testing.assert_allclose(s.groundtruth.stamps_s, [(T0 + k * 100_000_000) / 1e9 for k in range(5)], rtol=0,
                               atol=1e-6)


def test_rosbag_repairs_are_reported(tmp_path):
    bag = BagBuilder(1).write(tmp_path / "in.bag", disorder=True, rgb=False)
    rep = import_rosbag(bag, tmp_path / "seq")
    assert rep.counts["thermal"] == 5 and rep.counts["imu"] == 50
    assert "thermal: 1 frame(s) with a repeated header stamp dropped (first kept)" in rep.repairs
    assert "imu: 1 out-of-order stamp(s) sorted" in rep.repairs
    s = Sequence.open(tmp_path / "seq")
    assert np.all(np.diff(s.imu.stamps_ns) == 10_000_000)
    np.testing.assert_allclose(s.imu.gyro[10:12, 0], [0.010, 0.011])  # samples follow their stamps


def test_rosbag_sensors_yaml_and_gt_extrinsic(tmp_path):
    bag = BagBuilder(1).write(tmp_path / "in.bag", rgb=False)
    T_gt_body = make_T(np.eye(3), np.array([0.0, 0.0, 0.2]))
    yml = tmp_path / "sensors.yaml"
    yml.write_text(yaml.safe_dump({"sensors": {"thermal": {"intrinsics": [400.0, 401.0, 4.0, 3.0]},
                                               "imu": {"gyro_noise_density": 1e-3, "gyro_random_walk": 1e-5,
                                                       "accel_noise_density": 1e-2, "accel_random_walk": 1e-4}},
                                   "T_gt_body": T_gt_body.tolist()}))
    rep = import_rosbag(bag, tmp_path / "seq", sensors_yaml=yml)
    assert not any("sensors.imu" in w for w in rep.warnings) and not any("T_gt_body" in w for w in rep.warnings)
    s = Sequence.open(tmp_path / "seq")
    assert s.sensors.thermal.intrinsics == [400.0, 401.0, 4.0, 3.0] and s.sensors.imu.gyro_noise_density == 1e-3
    np.testing.assert_allclose(s.groundtruth.poses[3], gt_pose(3) @ T_gt_body, atol=1e-6)
    assert s.rgb is None


def test_rosbag_mono8_thermal_and_decode_errors(tmp_path):
    bag = BagBuilder(2).write(tmp_path / "b", thermal_encoding="mono8", gt=False, rgb=False)
    rep = import_rosbag(bag, tmp_path / "seq")
    assert any("8-bit thermal" in w for w in rep.warnings)
    s = Sequence.open(tmp_path / "seq")
    np.testing.assert_array_equal(s.thermal.load(2), thermal_frame(2) % 256)
    assert s.groundtruth is None
    b = BagBuilder(2)
    msg = b.image(T0, 0, thermal_frame(0), "mono16")
    msg.encoding = "yuv422"
    with pytest.raises(DataError, match="unsupported image encoding 'yuv422'"):
        decode_image(msg, "x")
    msg = b.image(T0, 0, thermal_frame(0), "mono16")
    msg.step = 4  # shorter than a row
    with pytest.raises(DataError, match=rf"x \(t={T0} ns\): image 8x6 mono16 with step 4"):
        decode_image(msg, "x")


@pytest.mark.parametrize("ros", [1, 2])
def test_truncated_bag(tmp_path, capsys, ros):
    bag = BagBuilder(ros).write(tmp_path / ("in.bag" if ros == 1 else "in2"), n_frames=20)
    data_file = bag if ros == 1 else next(bag.glob("*.db3"))
    raw = data_file.read_bytes()
    data_file.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(DataError, match=r"cannot read bag \(truncated or corrupt\?\) before any message was read"):
        import_rosbag(bag, tmp_path / "seq")
    assert not (tmp_path / "seq").exists()  # a failed import writes nothing
    code, _, err = run_cli(["import", "rosbag", str(bag), "--out", str(tmp_path / "new" / "seq2")], capsys)
    assert code == 2 and str(bag) in err and "truncated" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == [bag.name]  # not even the parent folder


def test_a_corrupt_bag_names_the_last_header_stamp_read(tmp_path):
    bag = BagBuilder(1).write(tmp_path / "in.bag", n_frames=20)
    raw = bytearray(bag.read_bytes())
    raw[len(raw) // 2: len(raw) // 2 + 2000] = bytes(2000)  # the index is intact, a chunk is not
    bag.write_bytes(bytes(raw))
    with pytest.raises(DataError,
                       match=r"cannot read bag \(truncated or corrupt\?\) after header stamp 1600000000\d{9} ns"):
        import_rosbag(bag, tmp_path / "seq")


def _tree(folder):
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_a_failed_import_leaves_the_existing_sequence_as_it_was(tmp_path, capsys):
    good = BagBuilder(1).write(tmp_path / "good.bag")
    seq = tmp_path / "seq"
    import_rosbag(good, seq)
    before = _tree(seq)
    bad = BagBuilder(1).write(tmp_path / "bad.bag", n_frames=20)
    bad.write_bytes(bad.read_bytes()[:5000])
    for extra in ([], ["--force"]):
        code, _, err = run_cli(["import", "rosbag", str(bad), "--out", str(seq), *extra], capsys)
        assert code == 2 and str(bad if extra else seq) in err
        assert _tree(seq) == before and len(Sequence.open(seq).thermal) == 5
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.bag", "good.bag", "seq"]  # no staging folder left


def test_an_import_replaces_a_non_empty_folder_only_with_force(tmp_path, capsys):
    bag = BagBuilder(2).write(tmp_path / "in2")
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    code, _, err = run_cli(["import", "rosbag", str(bag), "--out", str(out)], capsys)
    assert code == 2 and f"{out}: folder exists and is not empty; pass --force" in err
    assert _tree(out) == {"notes.txt": b"mine"}
    code, out_text, _ = run_cli(["import", "rosbag", str(bag), "--out", str(out), "--force"], capsys)
    assert code == 0 and "wrote" in out_text and not (out / "notes.txt").exists()
    assert len(Sequence.open(out).thermal) == 5
    empty = tmp_path / "empty"
    empty.mkdir()
    assert import_rosbag(bag, empty).counts["thermal"] == 5  # an empty folder holds nothing to lose


def test_missing_topic_and_wrong_type(tmp_path, capsys):
    bag = BagBuilder(1).write(tmp_path / "in.bag")
    with pytest.raises(DataError, match=r"thermal topic '/thermal/image_raw' not in the bag; "
                                        r"topics: .*/flir_boson/image_raw \[sensor_msgs/msg/Image\]"):
        import_rosbag(bag, tmp_path / "seq", thermal_topic="/thermal/image_raw")
    with pytest.raises(DataError, match="imu topic '/odom' has type nav_msgs/msg/Odometry"):
        import_rosbag(bag, tmp_path / "seq", imu_topic="/odom")
    code, out, err = run_cli(["import", "rosbag", str(bag), "--out", str(tmp_path / "ok"), "--rgb-topic", "none"],
                             capsys)
    assert code == 0 and "thermal 5" in out and "warning:" in err
    assert Sequence.open(tmp_path / "ok").rgb is None


# --------------------------------------------------------------------------------------- folders
from hybrid_tio.importers.folder import import_folder, read_stamps  # noqa: E402


def _sensor_yaml(path, body: dict, T_BS: np.ndarray | None = None):
    d = dict(body)
    if T_BS is not None:
        d["T_BS"] = {"cols": 4, "rows": 4, "data": T_BS.ravel().tolist()}
    path.write_text("%YAML:1.0\n" + yaml.safe_dump(d))  # EuRoC files carry OpenCV's directive


def _imu_csv(path, n=60, t0=T0 - 20_000_000):
    rows = ["#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
            "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]"]
    rows += [f"{t0 + k * 5_000_000},{0.001 * k},0,-0.5,0,0.1,{9.8 + 1e-3 * k}" for k in range(n)]
    path.write_text("\n".join(rows) + "\n")


T_B_CAM = make_T(R_from_euler(np.array([-np.pi / 2, 0.0, -np.pi / 2])), np.array([0.05, -0.01, 0.02]))
T_B_GT = make_T(R_from_euler(np.array([0.0, 0.0, 0.3])), np.array([0.1, 0.0, -0.05]))


def _euroc(root):
    mav = root / "mav0"
    for cam, make in (("cam0", thermal_frame), ("cam1", lambda k: rgb_frame(k)[:, :, 0])):
        (mav / cam / "data").mkdir(parents=True)
        rows = ["#timestamp [ns],filename"]
        for k in range(5):
            t = T0 + k * 50_000_000
            cv2.imwrite(str(mav / cam / "data" / f"{t}.png"), make(k))
            rows.append(f"{t},{t}.png")
        (mav / cam / "data.csv").write_text("\n".join(rows) + "\n")
        _sensor_yaml(mav / cam / "sensor.yaml", {"sensor_type": "camera", "rate_hz": 20, "resolution": [W, H],
                                                 "intrinsics": [5.0, 5.5, 4.0, 3.0],
                                                 "distortion_coefficients": [0.0, 0, 0, 0]}, T_B_CAM)
    (mav / "imu0").mkdir()
    _imu_csv(mav / "imu0" / "data.csv")
    _sensor_yaml(mav / "imu0" / "sensor.yaml", {"rate_hz": 200, "gyroscope_noise_density": 1.6968e-04,
                                                "gyroscope_random_walk": 1.9393e-05,
                                                "accelerometer_noise_density": 2.0e-3,
                                                "accelerometer_random_walk": 3.0e-3}, np.eye(4))
    (mav / "state_groundtruth_estimate0").mkdir()
    rows = ["#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], "
            "v_x, v_y, v_z"]
    for k in range(5):
        T = gt_pose(k)
        q = quat_xyzw_from_R(T[:3, :3])
        vals = [T[0, 3], T[1, 3], T[2, 3], q[3], q[0], q[1], q[2]]  # quaternion w first
        rows.append(f"{T0 + k * 50_000_000}," + ",".join(repr(float(v)) for v in vals) + ",0,0,0")
    (mav / "state_groundtruth_estimate0" / "data.csv").write_text("\n".join(rows) + "\n")
    _sensor_yaml(mav / "state_groundtruth_estimate0" / "sensor.yaml", {"sensor_type": "visual-inertial"}, T_B_GT)
    return root


import cv2  # noqa: E402


def test_euroc_folder(tmp_path, capsys):
    src = _euroc(tmp_path / "MH_01")
    rep = import_folder(src, tmp_path / "seq", rgb_cam="cam1")
    assert rep.counts == {"thermal": 5, "rgb": 5, "imu": 60, "groundtruth": 5}
    assert any("grayscale" in w for w in rep.warnings) and not any("sensors.imu" in w for w in rep.warnings)
    s = Sequence.open(tmp_path / "seq")
    np.testing.assert_array_equal(s.thermal.load(4), thermal_frame(4))
    np.testing.assert_array_equal(s.rgb.load(1), np.repeat(rgb_frame(1)[:, :, :1], 3, axis=2))
    assert s.sensors.thermal.intrinsics == [5.0, 5.5, 4.0, 3.0] and s.sensors.thermal.rate_hz == 20.0
    np.testing.assert_allclose(s.sensors.thermal.T_body_sensor, T_B_CAM, atol=1e-12)
    assert s.sensors.imu.gyro_noise_density == 1.6968e-04 and s.sensors.imu.rate_hz == 200.0
    np.testing.assert_allclose(s.imu.accel[10], [0, 0.1, 9.81])
    # GT tracks S; the body is the IMU (= B here): T_R_B = T_R_S T_BS^-1
    np.testing.assert_allclose(s.groundtruth.poses[2], gt_pose(2) @ np.linalg.inv(T_B_GT), atol=1e-6)
    code, out, _ = run_cli(["import", "folder", str(src), "--out", str(tmp_path / "seq2")], capsys)
    assert code == 0 and "thermal 5" in out and "rgb" not in out


def test_png_folder_with_stamps_and_tum_gt(tmp_path):
    src = tmp_path / "thr" / "img_left"
    src.mkdir(parents=True)
    stamps = []
    for k in range(6):
        cv2.imwrite(str(src / f"{k:06d}.png"), thermal_frame(k))
        stamps.append(f"{(T0 + k * 125_000_000) / 1e9:.6f}")
    (tmp_path / "timestamps.txt").write_text("\n".join(stamps) + "\n")
    _imu_csv(tmp_path / "imu.csv", n=200)
    gt = tmp_path / "gt.tum"
    from hybrid_tio.core.trajectory import Trajectory, write_tum
    gt_stamps = np.array([(T0 + k * 125_000_000) / 1e9 for k in range(6)])
    write_tum(gt, Trajectory(gt_stamps, np.array([gt_pose(k) for k in range(6)])))
    rep = import_folder(src, tmp_path / "seq", stamps=tmp_path / "timestamps.txt", imu_csv=tmp_path / "imu.csv", gt=gt)
    assert rep.counts == {"thermal": 6, "imu": 200, "groundtruth": 6}
    assert any("T_gt_body" in w for w in rep.warnings)
    s = Sequence.open(tmp_path / "seq")
    assert s.thermal.stamps_ns.tolist() == [T0 + k * 125_000_000 for k in range(6)]
    np.testing.assert_array_equal(s.thermal.load(5), thermal_frame(5))
    assert s.sensors.thermal.rate_hz == 8.0
    np.testing.assert_allclose(s.groundtruth.poses[3], gt_pose(3), atol=1e-6)

    (tmp_path / "short.txt").write_text("\n".join(stamps[:5]) + "\n")
    with pytest.raises(DataError, match="5 timestamps for 6 PNG files"):
        import_folder(src, tmp_path / "bad", stamps=tmp_path / "short.txt", imu_csv=tmp_path / "imu.csv")
    (tmp_path / "named.txt").write_text(f"{T0} 000000.png\n{T0 + 1} 000009.png\n")
    with pytest.raises(DataError, match=r"named.txt:2 \(t=\d+ ns\): image 000009.png is missing"):
        import_folder(src, tmp_path / "bad", stamps=tmp_path / "named.txt", imu_csv=tmp_path / "imu.csv")


def test_read_stamps_units(tmp_path):
    p = tmp_path / "s.txt"
    p.write_text("1600000000123456 a.png\n1600000000223456 b.png\n")
    t, names, lines = read_stamps(p, "auto")
    assert t.tolist() == [1600000000123456000, 1600000000223456000]
    assert names == ["a.png", "b.png"] and lines.tolist() == [1, 2]
    p.write_text("0\n100\n")
    assert read_stamps(p, "ns")[0].tolist() == [0, 100] and read_stamps(p, "auto")[0].tolist() == [0, 100_000_000_000]
    p.write_text("1.5,x.png\nabc\n")
    with pytest.raises(DataError, match=r"s\.txt:2: bad timestamp 'abc'"):
        read_stamps(p, "auto")


def test_folder_cli_errors(tmp_path, capsys):
    src = tmp_path / "pngs"
    src.mkdir()
    code, _, err = run_cli(["import", "folder", str(src), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "needs --stamps" in err
    code, _, err = run_cli(["import", "folder", str(tmp_path / "nope"), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "source folder not found" in err
    euroc = _euroc(tmp_path / "e")
    (euroc / "mav0" / "imu0" / "data.csv").write_text("#t\n1,0,0,0,0,0,nan\n2,0,0,0,0,0,1\n")
    code, _, err = run_cli(["import", "folder", str(euroc), "--out", str(tmp_path / "o2")], capsys)
    assert code == 2 and "imu0/data.csv:2" in err and "NaN" in err
    assert not (tmp_path / "o").exists() and not (tmp_path / "o2").exists()  # failed imports write nothing
