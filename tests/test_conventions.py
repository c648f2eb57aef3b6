"""Contract of the conventions module: exact agreement with GTSAM, round trips, frames."""
import gtsam
import numpy as np
import pytest

from hybrid_tio.core import conventions as cv


def _rand_pose(rng: np.random.Generator) -> np.ndarray:
    return cv.make_T(cv.so3_exp(rng.normal(size=3)), rng.normal(size=3))


@pytest.mark.parametrize("k", range(5))
def test_se3_log_exp_match_gtsam(k):
    rng = np.random.default_rng(k)
    T = _rand_pose(rng)
    p = gtsam.Pose3(T)
    np.testing.assert_allclose(cv.se3_log(T), gtsam.Pose3.Logmap(p), atol=1e-10)
    xi = rng.normal(size=6)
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


def test_quaternions_to_rotations_and_poses_batched():
    """(N, 4) quaternions give the (N, 3, 3) stack of the one-at-a-time rotations, scale ignored; make_T stacks the
    same way."""
    rng = np.random.default_rng(1)
    q = rng.normal(size=(5, 4)) * rng.uniform(0.5, 2.0, size=(5, 1))
    R = cv.R_from_quat_xyzw(q)
    assert R.shape == (5, 3, 3)
    for qi, Ri in zip(q, R):
        np.testing.assert_array_equal(Ri, cv.R_from_quat_xyzw(qi))
        np.testing.assert_allclose(Ri @ Ri.T, np.eye(3), atol=1e-12)
    with pytest.raises(ValueError):
        cv.R_from_quat_xyzw(np.vstack([q, np.zeros(4)]))
    t = rng.normal(size=(5, 3))
    T = cv.make_T(R, t)
    assert T.shape == (5, 4, 4)
    for Ti, Ri, ti in zip(T, R, t):
        np.testing.assert_array_equal(Ti, cv.make_T(Ri, ti))


def test_euler_convention_zyx():
    rpy = np.array([0.1, -0.2, 0.3])
    R = cv.R_from_euler(rpy)
    Rx, Ry, Rz = cv.so3_exp([0.1, 0, 0]), cv.so3_exp([0, -0.2, 0]), cv.so3_exp([0, 0, 0.3])
    np.testing.assert_allclose(R, Rz @ Ry @ Rx, atol=1e-12)
    np.testing.assert_allclose(cv.euler_from_R(R), rpy, atol=1e-12)


def test_euler_rate_jacobian_matches_finite_difference():
    rpy = np.array([0.3, -0.4, 1.2])
    R = cv.R_from_euler(rpy)
    J = cv.euler_rate_jacobian(rpy)
    eps = 1e-7
    for i in range(3):
        dw = np.zeros(3)
        dw[i] = eps
        d = (cv.euler_from_R(R @ cv.so3_exp(dw)) - rpy) / eps
        np.testing.assert_allclose(d, J[:, i], atol=1e-5)


def test_conjugate_relative_pose_and_covariance_match_gtsam_between(rng):
    T_bs = _rand_pose(rng)
    T_rel_s = _rand_pose(rng)
    T_rel_b = cv.conjugate_relative_pose(T_rel_s, T_bs)
    # Body motion equals sensor motion seen through the rigid mount.
    T_w_b0 = _rand_pose(rng)
    T_w_s0 = T_w_b0 @ T_bs
    T_w_s1 = T_w_s0 @ T_rel_s
    T_w_b1 = T_w_s1 @ cv.inv_T(T_bs)
    np.testing.assert_allclose(cv.relative_pose(T_w_b0, T_w_b1), T_rel_b, atol=1e-10)
    # A right perturbation of the sensor motion is an adjoint-mapped perturbation of the body motion.
    d = rng.normal(size=6) * 1e-6
    lhs = cv.se3_log(cv.inv_T(T_rel_b) @ cv.conjugate_relative_pose(T_rel_s @ cv.se3_exp(d), T_bs))
    np.testing.assert_allclose(lhs, cv.adjoint(T_bs) @ d, atol=1e-11)


def test_covariance_permutation_is_involution(rng):
    C = rng.normal(size=(6, 6))
    C = C @ C.T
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


# --------------------------------------------------------------- contract: shapes, dtypes, batches
# In the style of kornia's test_cardinality / test_exception / test_dtype: what each function accepts,
# what it returns, and that input of the wrong shape is an error, never a silently wrong answer.
BAD_SHAPES = [
    pytest.param(cv.skew, np.ones(4), id="skew-4"),
    pytest.param(cv.skew, np.ones(2), id="skew-2"),
    pytest.param(cv.so3_exp, np.ones(4), id="so3_exp-4"),
    pytest.param(cv.so3_exp, np.ones((3, 3)), id="so3_exp-3x3"),
    pytest.param(cv.so3_log, np.eye(2), id="so3_log-2x2"),
    pytest.param(cv.so3_log, np.tile(np.eye(3), (5, 1, 1)), id="so3_log-stack"),  # no batches: refused, not mixed
    pytest.param(cv.so3_right_jacobian, np.ones(4), id="so3_right_jacobian-4"),
    pytest.param(lambda R: cv.make_T(R, np.zeros(3)), np.eye(2), id="make_T-R-2x2"),
    pytest.param(lambda t: cv.make_T(np.eye(3), t), np.ones(4), id="make_T-t-4"),
    pytest.param(cv.inv_T, np.eye(3), id="inv_T-3x3"),
    pytest.param(cv.se3_exp, np.ones(5), id="se3_exp-5"),
    pytest.param(cv.se3_log, np.eye(3), id="se3_log-3x3"),
    pytest.param(cv.adjoint, np.eye(3), id="adjoint-3x3"),
    pytest.param(cv.cov_tr_to_rt, np.eye(5), id="cov_tr_to_rt-5x5"),
    pytest.param(cv.cov_rt_to_tr, np.eye(5), id="cov_rt_to_tr-5x5"),
    pytest.param(lambda C: cv.conjugate_covariance(C, np.eye(4)), np.eye(5), id="conjugate_covariance-5x5"),
    pytest.param(cv.quat_xyzw_from_R, np.eye(2), id="quat_xyzw_from_R-2x2"),
    pytest.param(cv.R_from_quat_xyzw, np.ones(3), id="R_from_quat_xyzw-3"),
    pytest.param(cv.euler_from_R, np.eye(2), id="euler_from_R-2x2"),
    pytest.param(cv.R_from_euler, np.ones(4), id="R_from_euler-4"),
    pytest.param(cv.gravity_aligned_rotation, np.ones(2), id="gravity_aligned_rotation-2"),
]


@pytest.mark.parametrize("fn,bad", BAD_SHAPES)
def test_wrong_shape_is_an_error(fn, bad):
    with pytest.raises((ValueError, IndexError, TypeError)):
        fn(bad)


@pytest.mark.parametrize("fn,bad", [(cv.se3_exp, np.zeros(7)), (cv.R_from_quat_xyzw, np.zeros(4)),
                                    (cv.gravity_aligned_rotation, np.zeros(3))],
                         ids=["se3_exp-7-vector", "zero-quaternion", "zero-specific-force"])
def test_silently_accepted_input_is_an_error(fn, bad):
    with pytest.raises(ValueError):
        fn(bad)


@pytest.mark.parametrize("fn,arg,shape", [
    (cv.so3_exp, [0, 0, 1], (3, 3)),
    (cv.skew, [1, 2, 3], (3, 3)),
    (cv.R_from_euler, [0, 0, 1], (3, 3)),
    (cv.R_from_quat_xyzw, [0, 0, 0, 2], (3, 3)),
    (cv.se3_exp, [0, 0, 1, 1, 2, 3], (4, 4)),
    (cv.inv_T, np.eye(4, dtype=np.int64), (4, 4)),
    (cv.quat_xyzw_from_R, np.eye(3, dtype=np.int64), (4,)),
    (cv.so3_log, np.eye(3, dtype=np.int64), (3,)),
    (cv.gravity_aligned_rotation, [0, 0, 10], (3, 3)),
])
def test_integer_input_gives_float64(fn, arg, shape):
    out = fn(arg)
    assert out.shape == shape and out.dtype == np.float64


def test_make_T_casts_to_float64_and_copies():
    R, t = np.eye(3, dtype=np.int64), np.array([1, 2, 3])
    T = cv.make_T(R, t)
    assert T.dtype == np.float64 and T[3].tolist() == [0.0, 0.0, 0.0, 1.0]
    T[0, 3] = 9.0
    assert t[0] == 1  # the result does not alias its inputs


def test_time_conversions_keep_shape_and_give_python_scalars_for_scalars():
    stamps = np.arange(6, dtype=np.int64).reshape(2, 3) * 500_000_000
    s = cv.ns_to_s(stamps)
    assert s.shape == (2, 3) and s.dtype == np.float64 and s[1, 2] == 2.5
    ns = cv.s_to_ns(s)
    assert ns.shape == (2, 3) and ns.dtype == np.int64
    np.testing.assert_array_equal(ns, stamps)
    assert type(cv.s_to_ns(np.float32(1.5))) is int and cv.s_to_ns(1.5) == 1_500_000_000
    assert type(cv.ns_to_s(np.int64(5))) is float and cv.ns_to_s(5) == 5e-9
    assert cv.s_to_ns([0.0000000014]).tolist() == [1]  # rounded to the nearest ns, not truncated


def test_inverse_and_relative_pose_work_on_stacks(rng):
    T = np.array([[_rand_pose(rng) for _ in range(5)] for _ in range(2)])  # (2, 5, 4, 4)
    inv = cv.inv_T(T)
    assert inv.shape == (2, 5, 4, 4)
    for i in range(2):
        for j in range(5):
            np.testing.assert_allclose(inv[i, j], np.linalg.inv(T[i, j]), atol=1e-12)
    rel = cv.relative_pose(T[0], T[1])
    assert rel.shape == (5, 4, 4)
    np.testing.assert_allclose(rel[3], np.linalg.inv(T[0, 3]) @ T[1, 3], atol=1e-12)
    np.testing.assert_allclose(T @ inv, np.broadcast_to(np.eye(4), T.shape), atol=1e-12)


def test_permutation_is_its_own_inverse_and_swaps_the_blocks():
    np.testing.assert_array_equal(cv.P_TR_TO_RT @ cv.P_TR_TO_RT, np.eye(6))
    x_tr = np.arange(6.0)  # [t0, t1, t2, r0, r1, r2]
    np.testing.assert_array_equal((cv.P_TR_TO_RT @ x_tr)[cv.ROT], x_tr[3:])
    np.testing.assert_array_equal((cv.P_TR_TO_RT @ x_tr)[cv.TRANS], x_tr[:3])
