"""Dataset windows and labels on a synthetic moving sequence (``tests.support.sequences``)."""
from __future__ import annotations

import numpy as np
import pytest

from hybrid_tio.core.errors import DataError
from hybrid_tio.core.manifest import read_manifest, tuning_sequences
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import Trajectory
from hybrid_tio.learned.dataset import DataConfig, PairDataset, frame_stride, imu_window
from hybrid_tio.learned.encoders import conv_output_size
from hybrid_tio.learned.normalisation import compute
from tests.support.sequences import write_moving_sequence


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


def test_tuning_sequences_are_train_and_validation_never_test(tmp_path):
    (tmp_path / "manifest.yaml").write_text("train: [a, b]\nval: [c]\ntest: [d]\n")
    assert tuning_sequences(tmp_path) == [tmp_path / "a", tmp_path / "b"]
    assert tuning_sequences(tmp_path, ["validation", "train"]) == [tmp_path / "c", tmp_path / "a", tmp_path / "b"]
    with pytest.raises(ValueError, match="not on test"):
        tuning_sequences(tmp_path, ["train", "test"])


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
    with pytest.raises(DataError, match=r"bad\.json: malformed normalisation statistics"):
        normalisation.load(tmp_path / "bad.json")


@pytest.mark.parametrize("entry", ["/etc", "../elsewhere", "a/../../b"])
def test_manifest_entries_may_not_leave_the_suite_folder(tmp_path, entry):
    (tmp_path / "manifest.yaml").write_text(f"train: ['{entry}']\n")
    with pytest.raises(DataError, match="outside the suite folder"):
        read_manifest(tmp_path)
