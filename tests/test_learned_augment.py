"""Training recipe options: per-frame and high-pass thermal normalisation, IMU dropout and clock-offset
augmentation."""
from __future__ import annotations

import cv2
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


def _static_pattern(rng: np.random.Generator, h: int = 96, w: int = 128) -> np.ndarray:
    """A camera's fixed pattern as the simulator draws it: vignetting, column stripes, per-pixel offsets."""
    yy, xx = np.mgrid[0:h, 0:w]
    r2 = ((xx - w / 2) ** 2 + (yy - h / 2) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
    return -30.0 * r2 + 2.0 * rng.standard_normal((1, w)) + 3.0 * rng.standard_normal((h, w))


def test_highpass_removes_the_static_pattern_and_keeps_scene_edges():
    rng = np.random.default_rng(1)
    hp = Normalisation(**{**NORM.__dict__, "thermal_mode": "highpass"})
    yy, xx = np.mgrid[0:96, 0:128]
    r2 = ((xx - 64) ** 2 + (yy - 48) ** 2) / (64**2 + 48**2)
    vignetted = np.rint(8000.0 - 30.0 * r2).astype(np.uint16)
    vignetted[10, 20], vignetted[50, 70] = 0, 16383  # a dead and a hot pixel
    out = hp.thermal(vignetted)  # output unit: the 2-count scale floor
    assert np.abs(out[12:84, 12:116]).max() < 1.0  # < 2 counts left of 30 inside the border band
    stripes = 4.0 * rng.standard_normal((1, 128))
    left = hp.thermal(np.rint(8000.0 + stripes + 0 * yy).astype(np.uint16))
    assert left[:, 8:120].std() < 0.5 * stripes.std() / 2.0  # column stripes at least halved
    edge = np.where(xx < 64, 8000.0, 8020.0)  # a 0.4 K step across the whole height (a door frame)
    e = hp.thermal(np.rint(edge).astype(np.uint16))
    assert e[:, 60:64].mean() < -2 and e[:, 64:68].mean() > 2  # the step survives, well above the floor


def test_highpass_lets_phase_correlation_see_a_shift_the_static_pattern_hides():
    """A 5 px pan of a corridor-like scene (flat walls, few edges, 0.5-0.8 K) behind a static pattern
    (vignetting, column stripes, 1-count pixel offsets, a few dead and hot pixels): per_frame frames match the
    pattern (shift ~0), highpass frames match the scene (shift ~5 px)."""
    rng = np.random.default_rng(2)
    yy, xx = np.mgrid[0:96, 0:128]
    r2 = ((xx - 64) ** 2 + (yy - 48) ** 2) / (64**2 + 48**2)
    pattern = -30.0 * r2 + 2.0 * rng.standard_normal((1, 128)) + rng.standard_normal((96, 128))
    scene = np.zeros((96, 160), np.float32)
    scene[:, 40:75] += 24.0
    scene[20:70, 95:120] -= 40.0
    scene[70:, :] += 16.0
    scene = cv2.GaussianBlur(scene, (0, 0), 1.0)
    bad = rng.choice(96 * 128, 6, replace=False)
    frames = []
    for x0 in (5, 0):
        f = (8000 + pattern + scene[:, x0 : x0 + 128] + 2.25 * rng.standard_normal((96, 128))).reshape(-1)
        f[bad[:3]], f[bad[3:]] = 0, 16383
        frames.append(np.rint(f).reshape(96, 128).astype(np.uint16))
    win = cv2.createHanningWindow((128, 96), cv2.CV_32F)
    shifts = {}
    for mode in ("per_frame", "highpass"):
        n = Normalisation(**{**NORM.__dict__, "thermal_mode": mode})
        (dx, _), _ = cv2.phaseCorrelate(n.thermal(frames[0]), n.thermal(frames[1]), win)
        shifts[mode] = dx
    assert abs(shifts["per_frame"]) < 1.0
    assert shifts["highpass"] == pytest.approx(5.0, abs=0.5)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("height", [5, 6, 96])
def test_column_medians_equal_numpys_median_bit_for_bit(height, dtype):
    """The highpass input the shipped model was trained on must not change with the faster median."""
    m = np.random.default_rng(height).normal(100.0, 7.0, size=(height, 11)).astype(dtype)
    m[0, 0] = m[1, 0]  # ties
    got = normalisation.column_medians(m)
    assert got.dtype == dtype and got.shape == (1, 11)
    np.testing.assert_array_equal(got, np.median(m, axis=0, keepdims=True))


def test_frame_normalised_refuses_the_global_mode():
    with pytest.raises(ValueError, match="statistics"):
        normalisation.frame_normalised(np.zeros((4, 4), np.uint16), "global")


def test_thermal_mode_round_trips_and_old_files_read_as_global(tmp_path):
    frames = [np.full((4, 4), 9000, np.uint16)]
    for mode in normalisation.THERMAL_MODES:
        normalisation.save(tmp_path / "m.json", normalisation.compute(frames, [], np.zeros((2, 5, 7)), mode))
        assert normalisation.load(tmp_path / "m.json").thermal_mode == mode
    norm = normalisation.compute(frames, [], np.zeros((2, 5, 7)), thermal_mode="per_frame")
    normalisation.save(tmp_path / "n.json", norm)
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
