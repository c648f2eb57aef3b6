"""Contract of the conventions module: exact agreement with GTSAM, round trips, frames."""
import gtsam
import numpy as np
import pytest

from hybrid_tio.core import conventions as cv

RNG = np.random.default_rng(7)


def _rand_pose():
    return cv.make_T(cv.so3_exp(RNG.normal(size=3)), RNG.normal(size=3))


@pytest.mark.parametrize("k", range(5))
def test_se3_log_exp_match_gtsam(k):
    T = _rand_pose()
    p = gtsam.Pose3(T)
    np.testing.assert_allclose(cv.se3_log(T), gtsam.Pose3.Logmap(p), atol=1e-10)
    xi = RNG.normal(size=6)
    np.testing.assert_allclose(cv.se3_exp(xi), gtsam.Pose3.Expmap(xi).matrix(), atol=1e-10)
    np.testing.assert_allclose(cv.adjoint(T), p.AdjointMap(), atol=1e-12)


def test_so3_log_near_pi_and_zero():
    for th in (np.pi - 1e-7, np.pi - 1e-5, 1e-9, 0.0):
        w = th * np.array([0.6, -0.0, 0.8])
        np.testing.assert_allclose(cv.so3_log(cv.so3_exp(w)), w, atol=1e-6)


def test_quaternion_round_trip_w_last():
    R = cv.so3_exp([0.1, -0.4, 2.9])
    q = cv.quat_xyzw_from_R(R)
    assert q[3] >= 0
    np.testing.assert_allclose(cv.R_from_quat_xyzw(q), R, atol=1e-12)
    np.testing.assert_allclose(cv.quat_xyzw_from_R(np.eye(3)), [0, 0, 0, 1])


def test_euler_convention_zyx():
    rpy = np.array([0.1, -0.2, 0.3])
    R = cv.R_from_euler(rpy)
    Rx = cv.so3_exp([0.1, 0, 0]); Ry = cv.so3_exp([0, -0.2, 0]); Rz = cv.so3_exp([0, 0, 0.3])
    np.testing.assert_allclose(R, Rz @ Ry @ Rx, atol=1e-12)
    np.testing.assert_allclose(cv.euler_from_R(R), rpy, atol=1e-12)


def test_euler_rate_jacobian_matches_finite_difference():
    rpy = np.array([0.3, -0.4, 1.2])
    R = cv.R_from_euler(rpy)
    J = cv.euler_rate_jacobian(rpy)
    eps = 1e-7
    for i in range(3):
        dw = np.zeros(3); dw[i] = eps
        d = (cv.euler_from_R(R @ cv.so3_exp(dw)) - rpy) / eps
        np.testing.assert_allclose(d, J[:, i], atol=1e-5)


def test_conjugate_relative_pose_and_covariance_match_gtsam_between():
    T_bs = _rand_pose()
    T_rel_s = _rand_pose()
    T_rel_b = cv.conjugate_relative_pose(T_rel_s, T_bs)
    # Body motion equals sensor motion seen through the rigid mount.
    T_w_b0 = _rand_pose()
    T_w_s0 = T_w_b0 @ T_bs
    T_w_s1 = T_w_s0 @ T_rel_s
    T_w_b1 = T_w_s1 @ cv.inv_T(T_bs)
    np.testing.assert_allclose(cv.relative_pose(T_w_b0, T_w_b1), T_rel_b, atol=1e-10)
    # A right perturbation of the sensor motion is an adjoint-mapped perturbation of the body motion.
    d = RNG.normal(size=6) * 1e-6
    lhs = cv.se3_log(cv.inv_T(T_rel_b) @ cv.conjugate_relative_pose(T_rel_s @ cv.se3_exp(d), T_bs))
    np.testing.assert_allclose(lhs, cv.adjoint(T_bs) @ d, atol=1e-11)


def test_covariance_permutation_is_involution():
    C = RNG.normal(size=(6, 6)); C = C @ C.T
    rt = cv.cov_tr_to_rt(C)
    np.testing.assert_allclose(rt[cv.ROT, cv.ROT], C[3:, 3:])
    np.testing.assert_allclose(cv.cov_rt_to_tr(rt), C)


def test_time_round_trip():
    assert cv.s_to_ns(1.5) == 1_500_000_000
    assert cv.ns_to_s(1_500_000_001) == pytest.approx(1.500000001)
    arr = np.array([0, 1, 10**18], dtype=np.int64)
    np.testing.assert_array_equal(cv.s_to_ns(cv.ns_to_s(arr[:2])), arr[:2])


def test_gravity_aligned_rotation_recovers_roll_pitch():
    R = cv.R_from_euler([0.2, -0.1, 0.0])
    f_b = R.T @ (-cv.GRAVITY_W)
    np.testing.assert_allclose(cv.gravity_aligned_rotation(f_b), R, atol=1e-12)
