"""Learned relative-pose factor: camera -> body mapping with exact numbers, error and whitened Jacobian."""
from __future__ import annotations

import gtsam
import numpy as np
import pytest

from hybrid_tio.core.conventions import adjoint, make_T, se3_exp, so3_exp
from hybrid_tio.core.relpose import RelativePose
from hybrid_tio.factors.graph_config import RelPoseConfig
from hybrid_tio.factors.relpose_factor import condition_covariance, mahalanobis, make_relpose_factor, sensor_to_body
from tests.support.jacobians import assert_factor_jacobians

X = gtsam.symbol_shorthand.X
# Forward-looking OpenCV camera on a body with x forward, z up: cam z -> body x, cam x -> -y, cam y -> -z.
R_BC = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
T_BC = make_T(R_BC, np.array([0.1, 0.0, 0.0]))  # camera 10 cm ahead of the IMU


def test_camera_forward_motion_is_body_x_with_permuted_covariance():
    sig_r, sig_t = np.array([0.01, 0.02, 0.03]), np.array([0.1, 0.2, 0.3])  # camera axes
    cov_tr = np.diag(np.r_[sig_t, sig_r] ** 2)  # network order [translation, rotation]
    rel = RelativePose(0, 100, make_T(np.eye(3), [0.0, 0.0, 1.0]), cov_tr)
    body = sensor_to_body(rel, make_T(R_BC, np.zeros(3)), order="tr")
    np.testing.assert_allclose(body.T, make_T(np.eye(3), [1.0, 0.0, 0.0]), atol=1e-15)
    # body x <- cam z, body y <- cam x, body z <- cam y; GTSAM order [rot, trans]
    np.testing.assert_allclose(body.cov, np.diag([0.03, 0.01, 0.02, 0.3, 0.1, 0.2]) ** 2, atol=1e-15)


def test_camera_yaw_with_lever_arm_gives_body_translation():
    th = 0.2
    # camera turns about its y axis (down): the body turns about -z; the lever arm swings sideways
    rel = RelativePose(0, 100, make_T(so3_exp([0.0, th, 0.0]), np.zeros(3)), np.eye(6) * 1e-4)
    body = sensor_to_body(rel, T_BC)
    np.testing.assert_allclose(body.T[:3, :3], so3_exp([0.0, 0.0, -th]), atol=1e-14)
    np.testing.assert_allclose(body.T[:3, 3], [0.1 * (1 - np.cos(th)), 0.1 * np.sin(th), 0.0], atol=1e-14)
    # rotation noise about the camera axes leaks into body translation through the lever arm
    A = adjoint(T_BC)
    np.testing.assert_allclose(body.cov, A @ (np.eye(6) * 1e-4) @ A.T, atol=1e-18)
    # the trans/rot block is [t]x for isotropic noise: yaw noise <-> y translation, pitch <-> z
    assert body.cov[4, 2] == pytest.approx(-0.1 * 1e-4, abs=1e-18)
    assert body.cov[5, 1] == pytest.approx(0.1 * 1e-4, abs=1e-18)
    assert body.cov[3, 0] == 0.0
    with pytest.raises(ValueError):
        sensor_to_body(rel, T_BC, order="xyz")


def test_factor_error_and_whitened_jacobian_exact():
    cov = np.diag([1e-4, 4e-4, 9e-4, 1e-2, 4e-2, 9e-2])
    T_meas = make_T(so3_exp([0.0, 0.0, 0.3]), [1.0, 0.5, 0.0])
    rel = RelativePose(0, 1, T_meas, cov)
    f = make_relpose_factor(X(0), X(1), rel, RelPoseConfig())
    delta = np.array([0.01, -0.02, 0.03, 0.1, 0.2, -0.3])
    v = gtsam.Values()
    v.insert(X(0), gtsam.Pose3())
    v.insert(X(1), gtsam.Pose3(T_meas @ se3_exp(delta)))
    # error = Log(T_meas^-1 X0^-1 X1) = delta; GTSAM's error() is half the squared Mahalanobis norm
    np.testing.assert_allclose(f.unwhitenedError(v), delta, atol=1e-12)
    assert f.error(v) == pytest.approx(0.5 * float(delta @ np.linalg.solve(cov, delta)), rel=1e-9)
    assert mahalanobis(rel, T_meas @ se3_exp(delta), RelPoseConfig()) == pytest.approx(2 * f.error(v), rel=1e-9)
    # at delta = 0: whitened A_j = diag(1/sigma), A_i = -A_j Ad(T_meas^-1), b = 0
    v.update(X(1), gtsam.Pose3(T_meas))
    A, b = f.linearize(v).jacobian()
    Ai, Aj = A[:, :6], A[:, 6:]
    np.testing.assert_allclose(np.abs(Aj), np.diag(1 / np.sqrt(np.diag(cov))), atol=1e-9)
    np.testing.assert_allclose(Aj.T @ Aj, np.linalg.inv(cov), rtol=1e-9)
    np.testing.assert_allclose(Ai, -Aj @ adjoint(np.linalg.inv(T_meas)), atol=1e-9)
    np.testing.assert_allclose(b, 0.0, atol=1e-12)


def test_covariance_scale_floor_and_robust_kernel():
    cfg = RelPoseConfig(cov_scale=4.0, min_sigma_rot=1e-3, min_sigma_trans=1e-2)
    c = condition_covariance(np.diag([1e-8, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4]), cfg)
    np.testing.assert_allclose(np.diag(c), [1e-6, 4e-4, 4e-4, 4e-4, 4e-4, 4e-4], rtol=1e-9)
    rel = RelativePose(0, 1, np.eye(4), np.eye(6) * 1e-2)
    big = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0])  # 10 sigma
    v = gtsam.Values()
    v.insert(X(0), gtsam.Pose3())
    v.insert(X(1), gtsam.Pose3(se3_exp(big)))
    plain = make_relpose_factor(X(0), X(1), rel, RelPoseConfig()).error(v)
    huber = make_relpose_factor(X(0), X(1), rel, RelPoseConfig(robust="huber", robust_k=1.345)).error(v)
    assert plain == pytest.approx(50.0)
    assert huber == pytest.approx(1.345 * 10.0 - 0.5 * 1.345**2, rel=1e-6)  # Huber loss of a 10-sigma residual


def test_camera_measurement_to_factor_end_to_end_exact():
    """Network output in camera frame and [t, r] order -> body factor: error and whitened Jacobian."""
    sig_t, sig_r = np.array([0.1, 0.2, 0.3]), np.array([0.01, 0.02, 0.03])  # camera x, y, z
    rel = RelativePose(0, 100, make_T(np.eye(3), [0.0, 0.0, 1.0]), np.diag(np.r_[sig_t, sig_r] ** 2))
    body = sensor_to_body(rel, make_T(R_BC, np.zeros(3)), order="tr")
    f = make_relpose_factor(X(0), X(1), body, RelPoseConfig())
    delta = np.array([0.003, 0.0, 0.0, 0.0, 0.0, 0.06])  # body roll and body z
    v = gtsam.Values()
    v.insert(X(0), gtsam.Pose3())
    v.insert(X(1), gtsam.Pose3(make_T(np.eye(3), [1.0, 0.0, 0.0]) @ se3_exp(delta)))
    # body roll <- camera z rotation (sigma 0.03), body z translation <- camera -y (sigma 0.2)
    assert f.error(v) == pytest.approx(0.5 * ((0.003 / 0.03) ** 2 + (0.06 / 0.2) ** 2), rel=1e-9)
    v.update(X(1), gtsam.Pose3(make_T(np.eye(3), [1.0, 0.0, 0.0])))
    A, b = f.linearize(v).jacobian()
    np.testing.assert_allclose(np.abs(A[:, 6:]), np.diag(1 / np.array([0.03, 0.01, 0.02, 0.3, 0.1, 0.2])), atol=1e-9)
    np.testing.assert_allclose(b, 0.0, atol=1e-12)


@pytest.mark.parametrize("order", ["rt", "tr"])
def test_body_factor_jacobians_match_numerical_at_a_generic_state(order, rng):
    """Correlated body covariance (lever arm) and a state far from the measurement: exact Jacobians."""
    A = rng.normal(size=(6, 6)) * 0.05
    T_meas = make_T(so3_exp(rng.normal(size=3) * 0.2), rng.normal(size=3))
    rel = RelativePose(0, 100, T_meas, A @ A.T + 1e-4 * np.eye(6))
    body = sensor_to_body(rel, T_BC, order=order)
    f = make_relpose_factor(X(0), X(1), body, RelPoseConfig())
    x0 = gtsam.Pose3(make_T(so3_exp(rng.normal(size=3)), rng.normal(size=3)))
    x1 = x0.compose(gtsam.Pose3(body.T @ se3_exp(rng.normal(size=6) * 0.1)))
    assert_factor_jacobians(f, {X(0): x0, X(1): x1})


def test_jacobian_helper_refuses_a_robust_factor():
    f = make_relpose_factor(X(0), X(1), RelativePose(0, 1, np.eye(4), np.eye(6)), RelPoseConfig(robust="huber"))
    with pytest.raises(TypeError, match="robust"):
        assert_factor_jacobians(f, {X(0): gtsam.Pose3(), X(1): gtsam.Pose3()})
