"""Translation direction from keyframe tracks: known answers on projected points (sign, covariance, outliers,
no parallax) and the keyframe tracker's rotation-predicted KLT on a warped image."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from hybrid_tio.core.conventions import so3_exp
from hybrid_tio.factors.baseline_config import FrontendConfig
from hybrid_tio.factors.direction_factor import tangent_basis
from hybrid_tio.factors.direction_frontend import (
    KeyframeDirections,
    KeyframePair,
    KeyframeTracker,
    measure_direction,
    sampson_minimum,
)
from hybrid_tio.factors.graph.camera_config import DirectionFactorConfig
from hybrid_tio.factors.vio_frontend import apply_homography, bearings, epipolar_terms

K = np.array([[120.0, 0.0, 63.5], [0.0, 120.0, 47.5], [0.0, 0.0, 1.0]])


def _project(P: np.ndarray) -> np.ndarray:
    q = P @ K.T
    return q[:, :2] / q[:, 2:3]


def _pair(R_c0_c1: np.ndarray, t: np.ndarray, n: int = 80, seed: int = 0,
          noise_px: float = 0.0) -> tuple[KeyframePair, np.ndarray]:
    """Points 2-8 m ahead of c0 seen from c0 and from c1 (c0 <- c1: X0 = R X1 + t)."""
    rng = np.random.default_rng(seed)
    P0 = np.c_[rng.uniform(-3, 3, n), rng.uniform(-2, 2, n), rng.uniform(2, 8, n)]
    P1 = (P0 - t) @ R_c0_c1  # R^T (X0 - t), row-wise
    p0, p1 = _project(P0), _project(P1)
    return KeyframePair(p0 + rng.normal(0, noise_px, p0.shape), p1 + rng.normal(0, noise_px, p1.shape)), P0


@pytest.mark.parametrize("t", [[0.0, 0.0, 0.3], [0.0, 0.0, -0.3], [0.2, -0.05, 0.1], [-0.25, 0.0, 0.0]])
def test_noise_free_tracks_give_the_exact_direction_with_its_sign(t):
    R = so3_exp([0.02, -0.15, 0.01])
    pair, _ = _pair(R, np.array(t))
    m = measure_direction(pair, K, R, FrontendConfig(), DirectionFactorConfig())
    assert m.problem is None and m.inliers == m.tracked == 80
    np.testing.assert_allclose(m.d, np.asarray(t) / np.linalg.norm(t), atol=1e-9)
    # no residual: the covariance is the floor
    np.testing.assert_allclose(m.cov, np.eye(2) * DirectionFactorConfig().min_sigma_rad**2, rtol=1e-6, atol=1e-15)


def test_the_covariance_follows_the_pixel_noise_and_covers_the_error():
    R, t = so3_exp([0.0, 0.1, 0.0]), np.array([0.1, 0.0, 0.3])
    cfg = DirectionFactorConfig(min_sigma_rad=1e-6, sigma_scale=1.0)
    nees, sig = [], []
    for seed in range(100):
        pair, _ = _pair(R, t, seed=seed, noise_px=0.1)  # far inside the RANSAC threshold (1.2 px): no truncation
        m = measure_direction(pair, K, R, FrontendConfig(), cfg)
        e = tangent_basis(m.d).T @ (t / np.linalg.norm(t))
        nees.append(e @ np.linalg.solve(m.cov, e))
        sig.append(np.sqrt(np.trace(m.cov)))
    assert 0.7 < np.mean(nees) / 2 < 1.5  # the Sampson-weighted covariance is consistent on independent pixel noise
    pair, _ = _pair(R, t, seed=0, noise_px=0.3)
    louder = measure_direction(pair, K, R, FrontendConfig(), cfg)
    assert np.sqrt(np.trace(louder.cov)) > 2.0 * np.median(sig)  # three times the noise
    scaled = measure_direction(pair, K, R, FrontendConfig(), DirectionFactorConfig(min_sigma_rad=1e-6, sigma_scale=3))
    np.testing.assert_allclose(scaled.cov, 9.0 * louder.cov, rtol=1e-9)


def _one_sided_pair(upper: bool, seed: int, noise_px: float) -> tuple[KeyframePair, np.ndarray]:
    """Tracks in one half of the image only (rows above or below the principal point, 1.5-10 m deep), the camera
    moving 0.15 m forward and slightly down: the geometry of a robot whose near floor fills the lower half."""
    rng = np.random.default_rng(seed)
    n = 120
    v = rng.uniform(0, 47.5, n) if upper else rng.uniform(47.5, 95, n)
    uv, Z = np.c_[rng.uniform(0, 127, n), v], rng.uniform(1.5, 10, n)
    P0 = np.c_[(uv - K[:2, 2]) / K[0, 0] * Z[:, None], Z]
    t = np.array([0.0, 0.01, 1.0]) / np.linalg.norm([0.0, 0.01, 1.0]) * 0.15
    p0, p1 = _project(P0), _project(P0 - t)
    return KeyframePair(p0 + rng.normal(0, noise_px, p0.shape), p1 + rng.normal(0, noise_px, p1.shape)), t


@pytest.mark.parametrize("upper", [True, False])
def test_tracks_in_one_half_of_the_image_do_not_pull_the_direction_towards_them(upper):
    # Sampson's reweighting alone (the starting point) is 2.0-2.4 deg off in elevation here, towards the tracks
    elevation = []
    for seed in range(60):
        pair, t = _one_sided_pair(upper, seed, noise_px=0.4)
        m = measure_direction(pair, K, np.eye(3), FrontendConfig(), DirectionFactorConfig())
        assert m.problem is None
        elevation.append(np.degrees(np.arcsin(m.d[1]) - np.arcsin(t[1] / np.linalg.norm(t))))
    assert abs(np.median(elevation)) < 0.4


def test_the_sampson_minimum_has_zero_gradient_and_its_jacobian_matches_differences():
    pair, _ = _pair(so3_exp([0.0, 0.1, 0.0]), np.array([0.1, -0.05, 0.3]), noise_px=0.5)
    R = so3_exp([0.0, 0.1, 0.0])
    x0, x1r = bearings(pair.p0, K), bearings(pair.p1, K) @ R.T
    normals = np.cross(x0, x1r)

    def residuals(d: np.ndarray) -> np.ndarray:
        return (normals @ d) / epipolar_terms(x0, x1r, d)[1]

    d, r, G, w = sampson_minimum(x0, x1r)
    assert np.all(w == 1.0)
    assert np.linalg.norm(d) == pytest.approx(1.0)
    np.testing.assert_allclose(r, residuals(d), rtol=1e-12)
    B, eps = tangent_basis(d), 1e-6
    numeric = np.stack([(residuals((d + eps * b) / np.linalg.norm(d + eps * b))
                         - residuals((d - eps * b) / np.linalg.norm(d - eps * b))) / (2 * eps) for b in B.T], axis=1)
    np.testing.assert_allclose(G, numeric, atol=1e-7 * np.abs(G).max())
    assert np.linalg.norm(G.T @ r) < 1e-9 * np.linalg.norm(G) * np.linalg.norm(r)  # a minimum of sum r^2


def test_a_cauchy_loss_discounts_biased_tracks_inside_the_ransac_threshold():
    R, t = so3_exp([0.0, 0.05, 0.0]), np.array([0.0, 0.0, 0.3])
    pair, _ = _pair(R, t, n=100, seed=4, noise_px=0.02)
    radial = pair.p0 - K[:2, 2]
    across = np.c_[-radial[:, 1], radial[:, 0]] / np.linalg.norm(radial, axis=1, keepdims=True)
    p1 = pair.p1.copy()
    p1[:20] += 0.9 * across[:20]  # a fifth of the tracks 0.9 px off their epipolar lines, all one way round
    biased = KeyframePair(pair.p0, p1)
    plain = measure_direction(biased, K, R, FrontendConfig(), DirectionFactorConfig())
    robust = measure_direction(biased, K, R, FrontendConfig(), DirectionFactorConfig(cauchy_px=0.3))
    assert plain.inliers == robust.inliers == 100  # all inside the 1.2 px threshold

    def angle(m):
        return np.degrees(np.arccos(np.clip(m.d @ t / np.linalg.norm(t), -1.0, 1.0)))

    assert angle(robust) < 0.5 * angle(plain)
    wide = measure_direction(biased, K, R, FrontendConfig(), DirectionFactorConfig(cauchy_px=1e6))
    np.testing.assert_allclose(wide.d, plain.d, atol=1e-9)  # a very wide loss is least squares
    np.testing.assert_allclose(wide.cov, plain.cov, rtol=1e-6)


def test_outliers_are_left_out_and_too_many_mark_the_pair_lost():
    R, t = so3_exp([0.0, 0.05, 0.0]), np.array([0.0, 0.0, 0.4])
    pair, _ = _pair(R, t, n=80)
    # forward motion: the epipolar lines run through the principal point; 15 px across them is far off every line
    radial = pair.p0 - K[:2, 2]
    across = np.c_[-radial[:, 1], radial[:, 0]] / np.linalg.norm(radial, axis=1, keepdims=True)
    p1 = pair.p1.copy()
    p1[:10] += 15.0 * across[:10]  # 10 of 80 wrong matches
    m = measure_direction(KeyframePair(pair.p0, p1), K, R, FrontendConfig(), DirectionFactorConfig())
    assert m.problem is None and m.inliers == 70
    np.testing.assert_allclose(m.d, t / np.linalg.norm(t), atol=1e-9)
    p1[:40] += 15.0 * across[:40]  # half of them: a frame of noise
    m = measure_direction(KeyframePair(pair.p0, p1), K, R, FrontendConfig(), DirectionFactorConfig())
    assert m.problem == "low_inlier_fraction" and m.d is None and not m.tracking
    few = measure_direction(KeyframePair(pair.p0[:10], pair.p1[:10]), K, R, FrontendConfig(), DirectionFactorConfig())
    assert few.problem == "few_inliers" and few.tracked == 10 and not few.tracking


def test_a_pure_rotation_has_no_parallax_and_is_not_a_loss():
    R = so3_exp([0.0, 0.2, 0.0])
    pair, _ = _pair(R, np.zeros(3))
    m = measure_direction(pair, K, R, FrontendConfig(), DirectionFactorConfig())
    assert m.problem == "no_parallax" and m.d is None and m.tracking and m.parallax_px < 1e-9


def test_the_keyframe_tracker_follows_a_large_rotation_from_the_gyros_prediction():
    rng = np.random.default_rng(0)
    tex = cv2.GaussianBlur(rng.uniform(0, 255, (96, 128)).astype(np.float32), (0, 0), 1.5)
    img0 = cv2.normalize(tex, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    R = so3_exp([0.0, 0.12, 0.0])  # 6.9 deg about camera y: a 14 px shift, most of a pyramid-less window
    H = K @ R.T @ np.linalg.inv(K)  # pixels of c0 -> c1 for a rotation (any depth)
    img1 = cv2.warpPerspective(img0, H, (128, 96), flags=cv2.INTER_LINEAR)
    cfg = FrontendConfig(klt_levels=0)  # no pyramid: only the prediction can bridge 14 px
    tracker = KeyframeTracker(K, cfg)
    assert tracker.match(img0, np.eye(3)) is None  # the first keyframe of a chain
    tracker.commit()
    pair = tracker.match(img1, R)
    assert len(pair.p0) > 40
    err = np.linalg.norm(pair.p1 - apply_homography(H, pair.p0), axis=1)
    assert np.median(err) < 0.1 and np.mean(err < 0.3) > 0.95
    blind = KeyframeTracker(K, cfg)
    blind.match(img0, np.eye(3))
    blind.commit()
    assert len(blind.match(img1, np.eye(3)).p0) < len(pair.p0) / 4  # without the prediction it loses them
    tracker.reset()
    assert tracker.match(img1, np.eye(3)) is None


def test_without_parallax_the_keyframe_is_held_until_max_keyframe_s():
    rng = np.random.default_rng(1)
    tex = cv2.GaussianBlur(rng.uniform(0, 255, (96, 128)).astype(np.float32), (0, 0), 1.5)
    still = cv2.normalize(tex, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    cfg = DirectionFactorConfig(keyframe_s=0.4, max_keyframe_s=1.0)
    directions = KeyframeDirections(K, FrontendConfig(), cfg, 10.0)
    loads = []

    def offer(t_s: float, R: np.ndarray | None = None) -> object:
        R = np.eye(3) if R is None else R
        return directions.offer(int(round(t_s * 1e9)), lambda: loads.append(t_s) or still, R)

    assert offer(0.0) is None and directions.keyframe_ns == 0  # the first frame of a chain
    assert offer(0.2) is None and loads == [0.0]  # not due: not even decoded
    assert offer(0.4) is None and offer(0.8) is None  # due, no parallax: held
    assert directions.keyframe_ns == 0 and loads == [0.0, 0.4, 0.8]
    m = offer(1.0)  # max_keyframe_s: the pair is given up and the frame starts the next link
    assert m.problem == "no_parallax" and m.tracking and directions.keyframe_ns == 1_000_000_000
    turned = offer(1.1, so3_exp([0.0, 0.2, 0.0]))  # a 0.2 rad turn forces a measurement at once
    assert turned is not None and directions.keyframe_ns == 1_100_000_000
    directions.reset()
    assert directions.keyframe_ns is None and offer(2.0) is None and directions.keyframe_ns == 2_000_000_000
