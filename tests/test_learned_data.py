"""Dataset windows, labels and the synthetic moving sequences the other learned tests share."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from hybrid_tio.core.conventions import GRAVITY_W, R_from_euler, make_T
from hybrid_tio.core.sensors import CameraSensor, ImuSensor, Radiometry, Sensors
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import Trajectory
from hybrid_tio.core.writer import SequenceWriter
from hybrid_tio.core.errors import DataError
from hybrid_tio.core.manifest import read_manifest
from hybrid_tio.learned.dataset import DataConfig, PairDataset, frame_stride, imu_window
from hybrid_tio.learned.encoders import conv_output_size
from hybrid_tio.learned.normalisation import compute
from hybrid_tio.learned.presets import EncoderConfig, ModelConfig

R_BODY_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
"""Forward-looking camera on a body with x forward, z up."""


def tiny_model_config(variant: str = "all_sf", width: int = 64, height: int = 48) -> ModelConfig:
    """A network small enough for unit tests (same structure as the presets)."""
    return ModelConfig(preset="test", variant=variant, width=width, height=height,
                       encoder=EncoderConfig(channels=[4, 4, 8, 8, 8, 8, 8, 8, 8], pooled_rows=1, pooled_cols=1),
                       imu_samples=5, imu_hidden=4, regressor_hidden=8, regressor_layers=2, head_dims=[8], dropout=0.0)


def write_moving_sequence(root: Path, *, seconds: float = 4.0, rate_hz: float = 15.0, width: int = 64, height: int = 48,
                          yaw_rate: float = 0.6, speed: float = 0.5, seed: int = 0, rgb: bool = True) -> Path:
    """A body driving a circle (constant yaw rate and forward speed) with a panoramic texture seen by a
    forward camera: image shift follows yaw, so the images carry the rotation. IMU at 200 Hz is exact."""
    rng = np.random.default_rng(seed)
    fx = width / 2.0
    pano_w = int(np.ceil(2 * np.pi * fx))
    base = rng.normal(size=(height, pano_w // 4 + 1))
    import cv2
    tex = cv2.resize(base, (pano_w, height), interpolation=cv2.INTER_CUBIC)
    sensors = Sensors(
        thermal=CameraSensor(rate_hz=rate_hz, width=width, height=height, intrinsics=[fx, fx, width / 2, height / 2],
                             T_body_sensor=make_T(R_BODY_CAM, [0.1, 0.0, 0.05]), radiometry=Radiometry()),
        imu=ImuSensor(rate_hz=200.0, gyro_noise_density=1e-4, gyro_random_walk=1e-5, accel_noise_density=1e-3, accel_random_walk=1e-4),
        rgb=CameraSensor(rate_hz=rate_hz, width=width, height=height, intrinsics=[fx, fx, width / 2, height / 2],
                         T_body_sensor=make_T(R_BODY_CAM, [0.1, 0.02, 0.05])) if rgb else None,
    )
    w = SequenceWriter(root, name=root.name, platform="handheld", sensors=sensors)
    t0 = 1_000_000_000
    n = int(seconds * rate_hz)
    t_ns = t0 + (np.arange(n) * 1e9 / rate_hz).astype(np.int64)

    def pose(t: float) -> np.ndarray:
        yaw = yaw_rate * t
        p = speed / yaw_rate * np.array([np.sin(yaw), 1 - np.cos(yaw), 0.0])
        return make_T(R_from_euler(np.array([0.0, 0.0, yaw])), p)

    for t in t_ns:
        ts = (t - t0) / 1e9
        shift = int(round(fx * yaw_rate * ts)) % pano_w
        crop = np.roll(tex, -shift, axis=1)[:, :width]
        w.add_frame("thermal", int(t), (16000 + 400 * crop + rng.normal(0, 3, crop.shape)).clip(0, 65535).astype(np.uint16))
        if rgb:
            g = (128 + 40 * crop).clip(0, 255).astype(np.uint8)
            w.add_frame("rgb", int(t), np.stack([g, 255 - g, g // 2], axis=-1))
    imu_t = np.arange(t0 - 200_000_000, int(t_ns[-1]) + 200_000_000, 5_000_000, dtype=np.int64)
    ts = (imu_t - t0) / 1e9
    gyro = np.tile([0.0, 0.0, yaw_rate], (len(ts), 1))
    acc = []
    for t in ts:
        R = pose(t)[:3, :3]
        a_w = speed * yaw_rate * np.array([-np.sin(yaw_rate * t), np.cos(yaw_rate * t), 0.0])
        acc.append(R.T @ (a_w - GRAVITY_W))
    w.write_imu("imu", imu_t, gyro, np.array(acc))
    gt_t = np.arange(t0 - 100_000_000, int(t_ns[-1]) + 100_000_000, 10_000_000) / 1e9
    w.write_groundtruth(Trajectory(gt_t, np.stack([pose(t - t0 / 1e9) for t in gt_t])))
    return w.close(tags=["test"])


def write_suite(root: Path, **kw) -> Path:
    """Three short moving sequences and a manifest (train: 2, val: 1, test: 1 = the val one)."""
    for i, name in enumerate(["a", "b", "c"]):
        write_moving_sequence(root / name, seed=i, yaw_rate=0.4 + 0.2 * i, **kw)
    (root / "manifest.yaml").write_text(yaml.safe_dump({"train": ["a", "b"], "val": ["c"], "test": ["c"]}))
    return root


@pytest.fixture(scope="module")
def seq(tmp_path_factory) -> Sequence:
    return Sequence.open(write_moving_sequence(tmp_path_factory.mktemp("learned") / "circle", seconds=3.0))


def test_imu_window_is_chronological_between_the_two_stamps(seq):
    t0, t1 = int(seq.thermal.stamps_ns[0]), int(seq.thermal.stamps_ns[3])
    w = imu_window(seq.imu, t0, t1, 20)
    assert w.shape == (20, 7)
    np.testing.assert_allclose(w[:, 6], (t1 - t0) / 1e9 / 19)
    np.testing.assert_allclose(w[:, 2], 0.6, atol=1e-9)  # yaw rate
    # the centripetal accel rotates with time: interpolated accel at each sample time matches the stream
    ts = np.linspace(t0, t1, 20)
    _, a = seq.imu.resample(ts)
    np.testing.assert_allclose(w[:, 3:6], a)
    with pytest.raises(ValueError):
        imu_window(seq.imu, t1, t0, 20)


def test_stride_targets_paper_rate():
    assert frame_stride(15.0, 4.5) == 3
    assert frame_stride(60.0, 4.5) == 13
    assert frame_stride(3.0, 4.5) == 1


def test_labels_of_circle_are_exact(seq):
    cfg = DataConfig(target_fps=5.0, cut_length=4)
    ds = PairDataset([seq], 64, 48, 5, cfg)
    cut = ds.all_cuts()[0]
    assert list(cut.frames) == [0, 3, 6, 9, 12]
    b = ds.batch([cut], compute([seq.thermal.load(0)], [], ds.raw_imu_windows([cut])))
    assert b.thermal.shape == (1, 4, 2, 48, 64) and b.imu.shape == (1, 4, 5, 7) and b.y.shape == (1, 4, 6)
    dt = 3 / 15.0
    # camera frame: z forward, x right, y down; body yaws left (+z) => camera rotates about -y
    np.testing.assert_allclose(b.y[0, :, 3:], np.tile([0.0, -0.6 * dt, 0.0], (4, 1)), atol=1e-6)
    # consecutive pair frames are shared: frame k of pair j is frame k-1 of pair j+1
    np.testing.assert_array_equal(b.thermal[0, 0, 1], b.thermal[0, 1, 0])


def test_size_mismatch_names_both_sizes(seq):
    from hybrid_tio.core.errors import DataError
    with pytest.raises(DataError, match="64x48 px but the model input is 128x96"):
        PairDataset([seq], 128, 96, 5, DataConfig())


def test_manifest_reading(tmp_path):
    (tmp_path / "manifest.yaml").write_text("train: [a, {name: b}]\nval: [c]\n")
    sp = read_manifest(tmp_path)
    assert sp["train"] == [tmp_path / "a", tmp_path / "b"] and sp["val"] == [tmp_path / "c"] and sp["test"] == []
    (tmp_path / "manifest.yaml").write_text("suite: x\nsplits: {train: [a], validation: [c], test: []}\n")
    assert read_manifest(tmp_path)["val"] == [tmp_path / "c"]
    (tmp_path / "manifest.yaml").write_text("val: [c]\n")
    from hybrid_tio.core.errors import DataError
    with pytest.raises(DataError, match="train split is empty"):
        read_manifest(tmp_path)


def test_conv_output_size_matches_network():
    import torch
    from hybrid_tio.learned.encoders import FlowNetSEncoder
    enc = FlowNetSEncoder([2] * 9)
    for w, h in [(128, 96), (464, 348), (64, 48)]:
        out = enc(torch.zeros(1, 6, h, w))
        assert (out.shape[-1], out.shape[-2]) == conv_output_size(w, h)


def test_chains_stay_inside_the_ground_truth(tmp_path):
    from hybrid_tio.core.trajectory import write_tum
    p = write_moving_sequence(tmp_path / "s", seconds=2.0)
    seq = Sequence.open(p)
    gt = seq.groundtruth
    cut_at = seq.thermal.stamps_ns[-1] / 1e9 - 0.004  # ground truth ends 4 ms before the last frame
    keep = gt.stamps_s <= cut_at
    write_tum(p / "groundtruth.tum", Trajectory(gt.stamps_s[keep], gt.poses[keep]))
    ds = PairDataset([Sequence.open(p)], 64, 48, 5, DataConfig(target_fps=15.0, cut_length=4))
    chain = ds.data[0].chain(1)
    assert chain[-1] == len(seq.thermal) - 2
    b = ds.batch(ds.all_cuts(), compute([seq.thermal.load(0)], [], np.zeros((1, 5, 7))))  # every label is covered
    assert np.all(np.isfinite(b.y))


def test_multi_rate_gives_several_strides_with_their_dt(seq):
    ds = PairDataset([seq], 64, 48, 5, DataConfig(target_fps=5.0, cut_length=2, gap_factors=[0.5, 1.0, 2.0]))
    assert ds.strides == [[2, 3, 6]]
    cuts = ds.all_cuts()
    gaps = {int(np.diff(c.frames)[0]) for c in cuts}
    assert gaps == {2, 3, 6}
    for c in cuts:
        w = ds.raw_imu_windows([c])
        np.testing.assert_allclose(w[:, :, 6], np.diff(c.frames)[0] / 15.0 / 4)


def test_normalisation_known_values_and_bad_file(tmp_path):
    from hybrid_tio.core.errors import DataError
    from hybrid_tio.learned import normalisation
    th = [np.full((2, 2), 100, np.uint16), np.full((2, 2), 300, np.uint16)]
    w = np.zeros((2, 3, 7))
    w[..., 6] = 0.05
    n = normalisation.compute(th, [], w)
    assert n.thermal_mean == 200.0 and n.thermal_std == 100.0
    assert n.imu_std[6] == pytest.approx(0.05 * 0.05 + 1e-6)  # constant dt: floored std
    np.testing.assert_allclose(n.thermal(np.array([[300]], np.uint16)), [[1.0]])
    normalisation.save(tmp_path / "n.json", n)
    assert normalisation.load(tmp_path / "n.json") == n
    (tmp_path / "bad.json").write_text('{"thermal_mean": 1}')
    with pytest.raises(DataError, match="bad.json: malformed normalisation statistics"):
        normalisation.load(tmp_path / "bad.json")


@pytest.mark.parametrize("entry", ["/etc", "../elsewhere", "a/../../b"])
def test_manifest_entries_may_not_leave_the_suite_folder(tmp_path, entry):
    (tmp_path / "manifest.yaml").write_text(f"train: ['{entry}']\n")
    with pytest.raises(DataError, match="outside the suite folder"):
        read_manifest(tmp_path)
