"""Perturbed sequence views: shuffled frames keep their pixels, static frames are constant up to noise,
a still IMU carries no rotation, shuffled IMU windows are a permutation of the real ones."""
from __future__ import annotations

import numpy as np
import pytest

from hybrid_tio.core.sequence import ImuData, Sequence
from hybrid_tio.learned import perturb
from tests.support.sequences import write_moving_sequence


@pytest.fixture(scope="module")
def seq(tmp_path_factory) -> Sequence:
    return Sequence.open(write_moving_sequence(tmp_path_factory.mktemp("perturb") / "s", seconds=2.0))


def _frames(stream) -> np.ndarray:
    return np.stack([stream.load(i) for i in range(len(stream))])


@pytest.mark.parametrize("name", ["thermal", "rgb"])
def test_shuffled_stream_has_the_same_pixels_in_another_order(seq, name):
    real = _frames(getattr(seq, name))
    view = perturb.perturbed(seq, f"{name}_shuffled", stride=3, seed=1)
    shuf = _frames(getattr(view, name))
    order = getattr(view, name).order
    assert not np.array_equal(order, np.arange(len(order)))
    np.testing.assert_array_equal(shuf, real[order])
    assert sorted(map(bytes, shuf)) == sorted(map(bytes, real))  # the same frames, as a multiset
    np.testing.assert_array_equal(getattr(view, name).stamps_ns, getattr(seq, name).stamps_ns)
    # the original is untouched
    assert view.imu is seq.imu and getattr(seq, name).load(0).tobytes() == real[0].tobytes()


@pytest.mark.parametrize("name, noise", [("thermal", perturb.THERMAL_NOISE_COUNTS), ("rgb", perturb.RGB_NOISE_LEVELS)])
def test_static_stream_is_the_first_frame_up_to_noise(seq, name, noise):
    first = getattr(seq, name).load(0).astype(np.float64)
    view = getattr(perturb.perturbed(seq, f"{name}_static", stride=3, seed=2), name)
    frames = _frames(view).astype(np.float64)
    assert view.load(0).dtype == getattr(seq, name).load(0).dtype
    d = frames - first
    assert abs(d.mean()) < 0.1 and abs(d.std() - noise) < 0.1 * noise  # noise of the stated size around frame 0
    assert not np.array_equal(frames[1], frames[2])  # independent noise per frame
    np.testing.assert_array_equal(view.load(3), view.load(3))  # the same pixels on every load


def test_still_imu_has_no_rotation_and_constant_specific_force(seq):
    view = perturb.perturbed(seq, "imu_zeroed", stride=3)
    assert np.all(view.imu.gyro == 0.0)
    np.testing.assert_allclose(view.imu.accel, np.repeat(seq.imu.accel.mean(0, keepdims=True), len(seq.imu), 0))
    np.testing.assert_array_equal(view.imu.stamps_ns, seq.imu.stamps_ns)
    assert view.thermal is seq.thermal and np.any(seq.imu.gyro != 0.0)


def test_shuffled_imu_windows_are_a_permutation():
    st = np.arange(0, 1_000_000_000, 10_000_000, dtype=np.int64)  # 100 Hz for 1 s
    vals = np.arange(len(st), dtype=np.float64)[:, None].repeat(3, 1)
    imu = ImuData(st, vals, -vals)
    edges = st[5::20][:4]  # 3 windows of 20 samples, 5 samples before, 35 after
    out = perturb.shuffle_imu_windows(imu, edges, np.random.default_rng(3))
    np.testing.assert_array_equal(out.stamps_ns, st)
    windows = [vals[5 + 20 * k:25 + 20 * k, 0] for k in range(3)]
    got = [out.gyro[5 + 20 * k:25 + 20 * k, 0] for k in range(3)]
    perm = [next(j for j in range(3) if np.array_equal(g, windows[j])) for g in got]
    assert sorted(perm) == [0, 1, 2] and perm != [0, 1, 2]
    np.testing.assert_array_equal(out.gyro[:5], vals[:5])
    np.testing.assert_array_equal(out.gyro[65:], vals[65:])
    np.testing.assert_array_equal(out.accel, -out.gyro)  # gyro and accel of a sample move together


def test_shuffled_imu_on_a_sequence_keeps_every_sample_between_network_frames(seq):
    import copy

    st = seq.imu.stamps_ns
    marked = copy.copy(seq)  # the circle's body IMU is constant: mark every sample with its index
    marked.imu = ImuData(st, np.arange(3 * len(st), dtype=float).reshape(-1, 3), np.zeros((len(st), 3)))
    edges = perturb.network_edges(seq, 3)
    view = perturb.perturbed(marked, "imu_shuffled", stride=3, seed=4)
    assert np.all(np.diff(view.imu.stamps_ns) > 0)
    inside = (st >= edges[0]) & (st < edges[-1])
    inside_view = (view.imu.stamps_ns >= edges[0]) & (view.imu.stamps_ns < edges[-1])
    real, shuf = marked.imu.gyro[inside, 0], view.imu.gyro[inside_view, 0]
    assert sorted(shuf) == sorted(real) and not np.array_equal(shuf, real)


def test_unknown_case_and_missing_stream_are_clear_errors(seq):
    with pytest.raises(ValueError, match="unknown perturbation"):
        perturb.perturbed(seq, "thermal_blurred", stride=3)
    assert perturb.perturbed(seq, "real", stride=3) is seq
    import copy

    no_rgb = copy.copy(seq)
    no_rgb.rgb = None
    with pytest.raises(ValueError, match="rgb/ stream"):
        perturb.perturbed(no_rgb, "rgb_static", stride=3)
