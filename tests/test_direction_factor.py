"""Camera translation-direction factor: the tangent basis, exact errors through the camera extrinsic (lever arm
included), the error as the angle (largest for a reversed path), the whitened error, and whitened Jacobians against
central differences (near the measurement and far from it)."""
from __future__ import annotations

import gtsam
import numpy as np
import pytest

from hybrid_tio.core.conventions import make_T, so3_exp
from hybrid_tio.factors.direction_factor import camera_translation, direction_error, direction_factor, tangent_basis
from tests.support.jacobians import assert_factor_jacobians, whitened_error

X = gtsam.symbol_shorthand.X
R_BODY_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
"""Camera z forward = body x, camera x right = body -y, camera y down = body -z."""
T_BC = make_T(R_BODY_CAM, [0.03, 0.0, 0.05])


@pytest.mark.parametrize("d", [[0, 0, 1], [1, 0, 0], [0, -1, 0], [0.3, -0.5, 0.81], [-0.577, 0.577, -0.577]])
def test_the_tangent_basis_is_orthonormal_and_orthogonal_to_d(d):
    d = np.asarray(d, float) / np.linalg.norm(d)
    B = tangent_basis(d)
    assert B.shape == (3, 2)
    np.testing.assert_allclose(B.T @ B, np.eye(2), atol=1e-15)
    np.testing.assert_allclose(d @ B, 0.0, atol=1e-15)
    np.testing.assert_allclose(np.cross(B[:, 0], B[:, 1]), d, atol=1e-15)  # right-handed (b1, b2, d)


def test_forward_and_sideways_body_motion_in_the_camera_frame():
    # 1 m forward and 1 m to the right (body -y), no rotation: the lever arm cancels
    t, _, _ = camera_translation(np.eye(4), make_T(np.eye(3), [1.0, -1.0, 0.0]), T_BC)
    np.testing.assert_allclose(t, [1.0, 0.0, 1.0], atol=1e-15)
    e, _, _ = direction_error(np.eye(4), make_T(np.eye(3), [1.0, -1.0, 0.0]), T_BC, tangent_basis([0.0, 0.0, 1.0]))
    # d = z: b1 = z x x = y, b2 = z x y = -x; u = [1, 0, 1] / sqrt 2, 45 deg from d towards x = -b2
    np.testing.assert_allclose(e, [0.0, -np.pi / 4], atol=1e-15)


def test_a_turn_on_the_spot_moves_the_camera_by_its_lever_arm():
    # yaw 90 deg about the body origin: the camera centre goes from (0.03, 0, 0.05) to (0, 0.03, 0.05) (world = body
    # 0); in c0 that is body (-0.03, 0.03, 0) = camera x -0.03 (body -y), y 0, z -0.03 (body x)
    t, _, _ = camera_translation(np.eye(4), make_T(so3_exp([0.0, 0.0, np.pi / 2]), np.zeros(3)), T_BC)
    np.testing.assert_allclose(t, [-0.03, 0.0, -0.03], atol=1e-15)


def test_the_error_vanishes_on_the_measured_direction_wherever_the_first_pose_is():
    T0 = make_T(so3_exp([0.1, -0.2, 2.0]), [3.0, -1.0, 1.2])
    T1 = T0 @ make_T(so3_exp([0.02, 0.01, -0.3]), [0.4, 0.1, -0.05])
    t, _, _ = camera_translation(T0, T1, T_BC)
    e, _, _ = direction_error(T0, T1, T_BC, tangent_basis(t / np.linalg.norm(t)))
    np.testing.assert_allclose(e, 0.0, atol=1e-15)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_error_is_the_angle_to_the_measured_direction_up_to_a_reversal(seed):
    rng = np.random.default_rng(seed)
    T0 = make_T(so3_exp(rng.normal(size=3)), rng.normal(size=3))
    T1 = T0 @ make_T(so3_exp(0.2 * rng.normal(size=3)), rng.normal(size=3))
    t, _, _ = camera_translation(T0, T1, T_BC)
    u = t / np.linalg.norm(t)
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    e, _, _ = direction_error(T0, T1, T_BC, tangent_basis(d))
    assert np.linalg.norm(e) == pytest.approx(np.arccos(u @ d), abs=1e-12)
    back, _, _ = direction_error(T0, T1, T_BC, tangent_basis(-u))  # the path runs exactly against the measurement
    assert np.linalg.norm(back) == pytest.approx(np.pi, abs=1e-9)  # the largest error, not none


def test_the_factor_whitens_its_error_by_the_measured_covariance():
    d = np.array([0.0, 0.0, 1.0])
    cov = np.diag([0.02, 0.05]) ** 2
    f = direction_factor(X(0), X(1), d, cov, T_BC, huber_k=None)
    values = {X(0): gtsam.Pose3(), X(1): gtsam.Pose3(make_T(np.eye(3), [1.0, -1.0, 0.0]))}
    np.testing.assert_allclose(whitened_error(f, values), [0.0 / 0.02, -np.pi / 4 / 0.05], atol=1e-12)
    robust = direction_factor(X(0), X(1), d, cov, T_BC, huber_k=1.345)
    assert isinstance(robust.noiseModel(), gtsam.noiseModel.Robust)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_whitened_jacobians_match_central_differences(seed):
    rng = np.random.default_rng(seed)
    T0 = make_T(so3_exp(rng.normal(size=3)), rng.normal(size=3))
    T1 = T0 @ make_T(so3_exp(0.2 * rng.normal(size=3)), [0.5, 0.0, 0.0] + 0.2 * rng.normal(size=3))
    T_bc = make_T(so3_exp(rng.normal(size=3)), 0.1 * rng.normal(size=3))
    t, _, _ = camera_translation(T0, T1, T_bc)
    d = t / np.linalg.norm(t) + 0.1 * rng.normal(size=3)  # off the prediction: a non-zero error
    d = -d if seed == 2 else t if seed == 3 else d  # nearly reversed; exactly on the prediction (the series)
    cov = np.array([[4e-4, 1e-4], [1e-4, 9e-4]])
    f = direction_factor(X(0), X(1), d, cov, T_bc, huber_k=None)
    assert_factor_jacobians(f, {X(0): gtsam.Pose3(T0), X(1): gtsam.Pose3(T1)})
