"""Training recipe options: per-frame thermal normalisation, IMU dropout and clock-offset augmentation."""
from __future__ import annotations

import numpy as np
import pytest

from hybrid_tio.core.sequence import Sequence
from hybrid_tio.learned import augment, normalisation
from hybrid_tio.learned.dataset import DataConfig, PairDataset, imu_window
from hybrid_tio.learned.normalisation import PER_FRAME_CLIP, Normalisation
from tests.support.sequences import write_moving_sequence

NORM = Normalisation(16000.0, 400.0, [128.0] * 3, [40.0] * 3, [0.0] * 6 + [0.013], [1.0] * 6 + [0.01])


@pytest.fixture(scope="module")
def seq(tmp_path_factory) -> Sequence:
    return Sequence.open(write_moving_sequence(tmp_path_factory.mktemp("aug") / "circle", seconds=2.0))


def test_per_frame_normalisation_removes_offset_and_gain():
    rng = np.random.default_rng(0)
    scene = rng.normal(0, 40, (2, 12, 16))
    a = (8000 + scene).astype(np.uint16)
    b = (11000 + 2 * scene).astype(np.uint16)  # another sequence offset and twice the contrast
    per = Normalisation(**{**NORM.__dict__, "thermal_mode": "per_frame"})
    xa, xb = per.thermal(a), per.thermal(b)
    np.testing.assert_allclose(xa, xb, atol=0.06)
    assert np.all(np.abs(np.median(xa, axis=(1, 2))) < 1e-6)
    mad = np.median(np.abs(xa - np.median(xa, axis=(1, 2), keepdims=True)), axis=(1, 2))
    np.testing.assert_allclose(1.4826 * mad, 1.0, rtol=0.02)
    hot = a.copy()
    hot[0, 0, 0] = 16383
    assert per.thermal(hot)[0, 0, 0] == PER_FRAME_CLIP
    flat = np.full((1, 12, 16), 9000, np.uint16)
    np.testing.assert_array_equal(per.thermal(flat), 0.0)  # the scale floor keeps a flat frame finite
    assert NORM.thermal(a).mean() == pytest.approx(((a.astype(np.float64) - 16000) / 400).mean(), rel=1e-5)


def test_thermal_mode_round_trips_and_old_files_read_as_global(tmp_path):
    frames = [np.full((4, 4), 9000, np.uint16)]
    norm = normalisation.compute(frames, [], np.zeros((2, 5, 7)), thermal_mode="per_frame")
    normalisation.save(tmp_path / "n.json", norm)
    assert normalisation.load(tmp_path / "n.json").thermal_mode == "per_frame"
    old = (tmp_path / "n.json").read_text().replace(',\n  "thermal_mode": "per_frame"', "")
    (tmp_path / "old.json").write_text(old)
    assert normalisation.load(tmp_path / "old.json").thermal_mode == "global"


def test_draw_hits_the_requested_fractions_and_bounds():
    cfg = augment.ImuAugmentConfig(dropout=0.3, offset_fraction=0.5, offset_max_s=1.5)
    c = augment.draw(cfg, 20000, np.random.default_rng(1))
    assert c.dropped.mean() == pytest.approx(0.3, abs=0.015)
    assert (c.shift_ns != 0).mean() == pytest.approx(0.5, abs=0.015)
    assert np.abs(c.shift_ns).max() <= 1.5e9 and np.abs(c.shift_ns).max() > 1.4e9
    none = augment.draw(augment.ImuAugmentConfig(), 100, np.random.default_rng(1))
    assert not none.dropped.any() and not none.shift_ns.any() and not augment.ImuAugmentConfig().active()


def test_drop_zeroes_only_the_dropped_cuts():
    imu = np.random.default_rng(2).normal(size=(3, 4, 5, 7)).astype(np.float32)
    out = augment.drop(imu, np.array([False, True, False]))
    assert np.all(out[1] == 0) and np.array_equal(out[[0, 2]], imu[[0, 2]]) and np.any(imu[1] != 0)


def test_shifted_imu_windows_are_read_later_on_the_imu_clock(seq):
    ds = PairDataset([seq], 64, 48, 5, DataConfig(target_fps=5.0))
    cut = ds.all_cuts()[:1]
    shift = np.array([123_000_000])
    b0, b1 = ds.batch(cut, NORM), ds.batch(cut, NORM, imu_shift_ns=shift)
    a, b = int(seq.thermal.stamps_ns[cut[0].frames[0]]), int(seq.thermal.stamps_ns[cut[0].frames[1]])
    want = NORM.imu(imu_window(seq.imu, a + 123_000_000, b + 123_000_000, 5))
    np.testing.assert_allclose(b1.imu[0, 0], want, rtol=1e-6)
    np.testing.assert_array_equal(b0.y, b1.y)  # labels stay on the frames
    np.testing.assert_array_equal(b0.thermal, b1.thermal)
