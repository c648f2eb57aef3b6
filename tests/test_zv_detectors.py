"""Zero-velocity detectors: known-answer statistics, noise-floor levels, and stance detection on
synthetic gait (slow, fast, long stop) against the stance truth."""
import numpy as np
import pytest

from hybrid_tio.factors import zv_detectors as zv

RATE = 200.0
SA, SG = 0.02, 0.002  # per-sample noise sigmas, m s^-2 and rad s^-1


def test_window_sum_known_answer():
    s, c = zv.window_sum(np.arange(1.0, 6.0), 3)
    np.testing.assert_allclose(s, [3, 6, 9, 12, 9])
    np.testing.assert_allclose(c, [2, 3, 3, 3, 2])
    s4, c4 = zv.window_sum(np.arange(1.0, 6.0), 4)  # window [k-2, k+2)
    np.testing.assert_allclose(s4, [3, 6, 10, 14, 12])
    np.testing.assert_allclose(c4, [2, 3, 4, 4, 3])


def test_constant_signals_known_answers():
    n, d, w = 50, 0.05, np.array([0.01, -0.02, 0.03])
    tilt = np.array([0.3, -0.2, 0.9])
    accel = np.tile((zv.G + d) * tilt / np.linalg.norm(tilt), (n, 1))
    gyro = np.tile(w, (n, 1))
    np.testing.assert_allclose(zv.shoe(accel, gyro, 5, SA, SG), d**2 / SA**2 + w @ w / SG**2, rtol=1e-9)
    np.testing.assert_allclose(zv.mv(accel, 5, SA), 0.0, atol=1e-6)
    np.testing.assert_allclose(zv.mag(accel, 5, SA), d**2 / SA**2, rtol=1e-9)
    np.testing.assert_allclose(zv.are(gyro, 5, SG), w @ w / SG**2, rtol=1e-12)


def test_noise_floor_levels():
    rng = np.random.default_rng(0)
    n = 20000
    accel = np.array([0.0, 0.0, zv.G]) + SA * rng.standard_normal((n, 3))
    gyro = SG * rng.standard_normal((n, 3))
    assert np.mean(zv.shoe(accel, gyro, 5, SA, SG)) == pytest.approx(6 - 2 / 5, rel=0.05)
    assert np.mean(zv.mv(accel, 5, SA)) == pytest.approx(3 * 4 / 5, rel=0.05)
    assert np.mean(zv.mag(accel, 5, SA)) == pytest.approx(1.0, rel=0.05)
    assert np.mean(zv.are(gyro, 5, SG)) == pytest.approx(3.0, rel=0.05)


def test_bad_shapes_raise():
    with pytest.raises(ValueError, match="shape"):
        zv.shoe(np.zeros((5, 2)), np.zeros((5, 3)), 3, SA, SG)
    with pytest.raises(ValueError, match="differ"):
        zv.shoe(np.zeros((5, 3)), np.zeros((4, 3)), 3, SA, SG)
    with pytest.raises(ValueError, match="unknown"):
        zv.detect(np.zeros((5, 3)), np.zeros((5, 3)), RATE, SA, SG, zv.ZvDetectorConfig(), name="lstm")


def test_clean_mask_and_runs():
    m = np.array([1, 1, 1, 0, 1, 1, 1, 0, 0, 0, 1, 0, 0, 0], bool)
    s, e = zv.runs(m)
    np.testing.assert_array_equal(s, [0, 4, 10])
    np.testing.assert_array_equal(e, [3, 7, 11])
    out = zv.clean_mask(m, 2)
    np.testing.assert_array_equal(out, [1, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0])


def synthetic_gait(rng, stride_s: float, stance_frac: float, stop_s: float = 0.0, n_steps: int = 8):
    """Foot-like IMU: stance = still + micro-roll (scaled with gait speed); swing = strong motion."""
    accel, gyro, truth = [], [], []
    speed = 1.0 / stride_s  # faster gait -> livelier stance
    for k in range(n_steps):
        ns = int(stride_s * stance_frac * RATE)
        nw = int(stride_s * RATE) - ns
        if k == n_steps // 2 and stop_s > 0:
            ns += int(stop_s * RATE)
        t = np.arange(ns) / RATE
        roll = 0.05 * speed**2 * np.sin(2 * np.pi * 3 * t)
        accel.append(np.column_stack([0.02 * speed**2 * np.sin(7 * t), np.zeros(ns), np.full(ns, zv.G)]))
        gyro.append(np.column_stack([roll, np.zeros(ns), np.zeros(ns)]))
        truth.append(np.ones(ns, bool))
        ph = np.linspace(0, np.pi, nw)
        amp = 8.0 * speed**2
        accel.append(np.column_stack([amp * np.sin(2 * ph), np.zeros(nw), zv.G + amp * np.sin(ph)]))
        gyro.append(np.column_stack([np.zeros(nw), 4.0 * speed * np.sin(ph), np.zeros(nw)]))
        truth.append(np.zeros(nw, bool))
    a, g = np.concatenate(accel), np.concatenate(gyro)
    return a + SA * rng.standard_normal(a.shape), g + SG * rng.standard_normal(g.shape), np.concatenate(truth)


@pytest.mark.parametrize("stride_s,stance_frac,stop_s", [(1.1, 0.45, 0.0), (0.55, 0.3, 0.0), (1.0, 0.4, 20.0)])
def test_adaptive_detects_slow_fast_and_long_stop(stride_s, stance_frac, stop_s):
    rng = np.random.default_rng(1)
    a, g, truth = synthetic_gait(rng, stride_s, stance_frac, stop_s)
    cfg = zv.ZvDetectorConfig()
    _, mask = zv.detect(a, g, RATE, SA, SG, cfg, "adaptive")
    p, r = zv.precision_recall(mask, truth)
    assert p > 0.95 and r > 0.85, (p, r)
    # every true stance phase gets at least one detection (no missed steps)
    for s, e in zip(*zv.runs(truth)):
        assert mask[s:e].any()
    if stop_s:
        s, e = max(zip(*zv.runs(truth)), key=lambda se: se[1] - se[0])
        assert mask[s + 50:e - 50].all()  # never drops out of a long stop ...
        assert not mask[e + 20:e + 60].any()  # ... and leaves it when the foot moves


def test_fixed_threshold_shows_why_adaptive_exists():
    """A SHOE threshold tuned to slow gait misses the livelier stances of fast gait."""
    rng = np.random.default_rng(2)
    cfg = zv.ZvDetectorConfig()
    cfg.shoe.gamma = 1000.0
    a, g, truth = synthetic_gait(rng, 1.1, 0.45)
    _, m_slow = zv.detect(a, g, RATE, SA, SG, cfg, "shoe")
    a, g, truth_fast = synthetic_gait(rng, 0.55, 0.3)
    _, m_fast = zv.detect(a, g, RATE, SA, SG, cfg, "shoe")
    assert zv.precision_recall(m_slow, truth)[1] > 0.8
    assert zv.precision_recall(m_fast, truth_fast)[1] < 0.5


def test_precision_recall_known_answer():
    m = np.array([1, 1, 0, 0, 1], bool)
    t = np.array([1, 0, 0, 1, 1], bool)
    assert zv.precision_recall(m, t) == pytest.approx((2 / 3, 2 / 3))
    p, r = zv.precision_recall(np.zeros(3, bool), np.zeros(3, bool))
    assert np.isnan(p) and np.isnan(r)


def test_mask_from_intervals():
    t = np.arange(10) * 100
    m = zv.mask_from_intervals(t, np.array([[100, 300], [650, 700], [850, 2000]]))
    np.testing.assert_array_equal(m, [0, 1, 1, 1, 0, 0, 0, 1, 0, 1])
