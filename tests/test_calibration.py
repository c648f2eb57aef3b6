"""Calibration maths: known NEES, chi-square bounds from the field notes, coverage, recalibration."""
import numpy as np
import pytest
from scipy import stats

from hybrid_tio.core.conventions import make_T, se3_exp, so3_exp, so3_log
from hybrid_tio.core.nees import consistency, positive_definite
from hybrid_tio.core.relpose import RelativePose
from hybrid_tio.core.trajectory import Trajectory
from hybrid_tio.eval import calibration as cal


def _random_covs(rng, n, d=6, spread=2.0):
    """Random SPD covariances with eigenvalues spanning ``spread`` decades."""
    Q, _ = np.linalg.qr(rng.normal(size=(n, d, d)))
    lam = 10.0 ** rng.uniform(-spread, 0.0, size=(n, d))
    return np.einsum("nij,nj,nkj->nik", Q, lam, Q)


def _draw(rng, covs, factor=1.0):
    L = np.linalg.cholesky(factor * covs)
    return np.einsum("nij,nj->ni", L, rng.normal(size=covs.shape[:2]))


def test_nees_known_answer():
    cov = np.diag([1.0, 4.0, 1.0, 1.0, 1.0, 9.0])
    e = np.array([1.0, 2.0, 0.0, 0.0, 0.0, 3.0])
    assert cal.nees(e[None], cov[None])[0] == pytest.approx(3.0)
    # Correlated 2-D case: S = [[2,1],[1,2]], e = [1,1] -> e^T S^-1 e = 2/3.
    assert cal.nees(np.array([[1.0, 1.0]]), np.array([[[2.0, 1.0], [1.0, 2.0]]]))[0] == pytest.approx(2.0 / 3.0)


def test_nees_rejects_non_positive_definite_and_symmetrises():
    good = np.eye(6)
    bad = np.diag([1.0, 1, 1, 1, 1, -1e-9])
    stack = np.stack([good, bad, np.full((6, 6), np.nan)])
    np.testing.assert_array_equal(positive_definite(stack), [True, False, False])
    with pytest.raises(ValueError, match="covariance 1 \\(of 2\\) is not positive definite"):
        cal.nees(np.ones((2, 6)), np.stack([good, bad]))
    skew = np.eye(6)
    skew[0, 1] = 1e-12  # asymmetric round-off from a CSV
    assert cal.nees(np.ones((1, 6)), skew[None])[0] == pytest.approx(6.0)


@pytest.mark.parametrize("n,lo,hi", [(100, 5.34, 6.70), (1000, 5.79, 6.22)])
def test_anees_bounds_match_field_notes(n, lo, hi):
    b = cal.anees_bounds(n, 6)
    assert b[0] == pytest.approx(lo, abs=0.005) and b[1] == pytest.approx(hi, abs=0.005)


def test_coverage_nominal_for_own_covariance_and_low_for_twice():
    rng = np.random.default_rng(0)
    covs = _random_covs(rng, 4000)
    eps = cal.nees(_draw(rng, covs), covs)
    cov_ok = cal.coverage(eps, 6)
    for p, frac in cov_ok.items():
        assert abs(frac - p) < 0.025
    eps2 = cal.nees(_draw(rng, covs, 2.0), covs)
    cov_bad = cal.coverage(eps2, 6)
    assert cov_bad[0.95] < 0.80 and cov_bad[0.68] < 0.40
    # Single-sample gates from the field notes.
    assert stats.chi2.ppf(0.95, 6) == pytest.approx(12.59, abs=0.01)


def test_consistency_known_answer_and_agreement_with_the_summary():
    # d = 2: ANEES/d = mean(0.5, 3, 10) / 2 = 2.25; chi2_2(0.95) = 5.99 keeps 2 of 3.
    assert consistency(np.array([0.5, 3.0, 10.0]), 2) == {"anees_over_d": pytest.approx(2.25),
                                                          "coverage95": pytest.approx(2 / 3)}
    assert consistency(np.zeros(0), 6) == {"anees_over_d": None, "coverage95": None}
    rng = np.random.default_rng(3)
    covs = _random_covs(rng, 200)
    e = _draw(rng, covs, 1.5)
    s, c = cal.summarize(e, covs), consistency(cal.nees(e, covs), 6)
    assert c["anees_over_d"] == s["anees_over_d"] and c["coverage95"] == s["coverage"]["0.95"]


def test_reliability_and_miscalibration_area():
    p = np.linspace(0, 1, 11)
    assert cal.miscalibration_area(p, p) == 0.0
    assert cal.miscalibration_area(p, np.ones_like(p)) == pytest.approx(0.5)
    rng = np.random.default_rng(1)
    covs = _random_covs(rng, 3000)
    pp, emp = cal.reliability_curve(cal.nees(_draw(rng, covs), covs), 6)
    assert emp[0] == 0.0 and emp[-1] == 1.0 and np.all(np.diff(emp) >= 0)
    assert cal.miscalibration_area(pp, emp) < 0.02
    _, emp_over = cal.reliability_curve(cal.nees(_draw(rng, covs, 3.0), covs), 6)
    assert cal.miscalibration_area(pp, emp_over) > 0.2


def test_per_axis_z_and_sharpness():
    cov = np.diag([4.0, 1.0, 1.0, 1.0, 1.0, 0.25])[None]
    z = cal.per_axis_z(np.array([[2.0, 1.0, 0, 0, 0, 1.0]]), cov)
    np.testing.assert_allclose(z, [[1.0, 1.0, 0, 0, 0, 2.0]])
    # |S|^(1/12) for S = diag(s^2) (6x) is s.
    assert cal.sharpness(np.stack([np.eye(6) * 0.01, np.eye(6) * 0.04])) == pytest.approx(0.15)
    bs = cal.block_sharpness(np.diag([1e-4] * 3 + [4e-2] * 3)[None])
    assert bs["rot_rad"] == pytest.approx(0.01) and bs["trans_m"] == pytest.approx(0.2)


def test_recalibration_scale_recovers_known_factor_and_fixes_test_split():
    rng = np.random.default_rng(2)
    val_c, test_c = _random_covs(rng, 3000), _random_covs(rng, 3000)
    val_e, test_e = _draw(rng, val_c, 3.0), _draw(rng, test_c, 3.0)
    r = cal.fit_recalibration(val_e, val_c, "scale")
    assert r.params[0] == pytest.approx(3.0, rel=0.03)
    before, after = cal.summarize(test_e, test_c), cal.summarize(test_e, r.apply(test_c))
    assert before["anees_over_d"] == pytest.approx(3.0, rel=0.05)
    assert 0.95 < after["anees_over_d"] < 1.05 and 0.93 < after["coverage"]["0.95"] < 0.97
    assert after["nll"] < before["nll"]
    assert cal.Recalibration.from_dict(r.to_dict()) == r


def test_recalibration_per_axis_recovers_axis_factors():
    rng = np.random.default_rng(3)
    covs = _random_covs(rng, 4000, spread=1.0)
    a_true = np.log([2.0, 1.0, 0.5, 1.5, 1.0, 3.0])
    D = np.exp(a_true)
    e = _draw(rng, covs * D[:, None] * D[None, :])
    r = cal.fit_recalibration(e, covs, "per_axis")
    np.testing.assert_allclose(np.exp(r.params), D, rtol=0.06)


def test_recalibration_log_affine_recovers_power_and_offset():
    rng = np.random.default_rng(4)
    covs = _random_covs(rng, 4000, spread=3.0)
    true = cal.Recalibration("log_affine", (0.8, 0.5))
    e = _draw(rng, true.apply(covs))
    r = cal.fit_recalibration(e, covs, "log_affine")
    assert r.params[0] == pytest.approx(0.8, abs=0.03) and r.params[1] == pytest.approx(0.5, abs=0.15)
    # apply() with alpha = 1 is the plain scale.
    doubled = cal.Recalibration("log_affine", (1.0, np.log(2.0))).apply(covs)
    np.testing.assert_allclose(doubled, 2.0 * covs, rtol=1e-9, atol=1e-14)


def test_fit_rejects_bad_kind_and_tiny_input():
    with pytest.raises(ValueError, match="at least 2"):
        cal.fit_recalibration(np.zeros((1, 6)), np.eye(6)[None], "scale")
    with pytest.raises(ValueError, match="unknown"):
        cal.fit_recalibration(np.ones((3, 6)), np.stack([np.eye(6)] * 3), "bogus")


def test_non_overlapping_greedy():
    iv = np.array([[0, 10], [5, 15], [10, 20], [20, 30], [25, 26]])
    np.testing.assert_array_equal(cal.non_overlapping(iv), [0, 2, 3])


def _gt_traj(n=21):
    t = np.linspace(0.0, 2.0, n)
    poses = np.array([make_T(so3_exp([0, 0, 0.3 * s]), [s, 0.5 * s**2, 0.1]) for s in t])
    return Trajectory(t, poses)


def test_measurement_errors_are_exact_tangent_offsets():
    gt = _gt_traj()
    rng = np.random.default_rng(5)
    meas, truth = [], []
    for k in range(0, 20, 2):
        T_rel = np.linalg.inv(gt.poses[k]) @ gt.poses[k + 2]
        xi = rng.normal(scale=0.01, size=6)
        # T_gt_rel = T_meas Exp(xi)  =>  e = Log(T_meas^-1 T_gt_rel) = xi.
        meas.append(RelativePose(int(gt.stamps_s[k] * 1e9), int(gt.stamps_s[k + 2] * 1e9),
                                 T_rel @ np.linalg.inv(se3_exp(xi)), np.eye(6) * 1e-4))
        truth.append(xi)
    meas.append(RelativePose(int(1.9e9), int(3.0e9), np.eye(4), np.eye(6)))  # beyond ground truth: dropped
    e, c, iv = cal.measurement_errors(meas, gt)
    assert e.shape == (10, 6) and c.shape == (10, 6, 6) and iv.shape == (10, 2)
    np.testing.assert_allclose(e, truth, atol=1e-7)


def test_state_errors_first_alignment_removes_a_frame_change():
    gt = _gt_traj()
    xi = np.array([0.01, 0, 0, 0, 0.02, 0])
    for kind, offset in (("full", make_T(so3_exp([0.2, -0.1, 1.0]), [3.0, -2.0, 0.5])),
                         ("yaw", make_T(so3_exp([0, 0, 1.0]), [3.0, -2.0, 0.5]))):
        est_poses = offset[None] @ gt.poses @ np.linalg.inv(se3_exp(xi))[None]
        est_poses[0] = offset @ gt.poses[0]
        est = Trajectory(gt.stamps_s, est_poses)
        e, _ = cal.state_errors(est, gt, gt.stamps_s, align=kind)
        np.testing.assert_allclose(e[0], 0, atol=1e-9)
        np.testing.assert_allclose(e[1:], np.tile(xi, (20, 1)), atol=1e-7)
        e_none, _ = cal.state_errors(est, gt, gt.stamps_s, align="none")
        assert np.abs(e_none[1:, 3:]).max() > 1.0


def test_yaw_alignment_keeps_roll_and_pitch_errors():
    T_gt0 = make_T(so3_exp([0, 0, 0.5]), [1.0, 2.0, 0.0])
    T_est0 = make_T(so3_exp([0.05, 0, -0.3]), [0.0, 0.0, 0.0])
    A = cal.first_pose_alignment(T_gt0, T_est0, "yaw")
    np.testing.assert_allclose(A[2, :3], [0, 0, 1], atol=1e-12)  # a pure yaw about world z
    np.testing.assert_allclose((A @ T_est0)[:3, 3], T_gt0[:3, 3], atol=1e-12)
    tilt = so3_log((A @ T_est0)[:3, :3].T @ T_gt0[:3, :3])
    assert 0.04 < np.linalg.norm(tilt) < 0.06
    with pytest.raises(ValueError):
        cal.first_pose_alignment(T_gt0, T_est0, "bogus")


def test_goal_scale_meets_both_goals_or_splits_the_gap_between_them():
    from hybrid_tio.core.nees import goal_scale

    k95 = stats.chi2.ppf(0.95, 6)
    light = stats.chi2.ppf((np.arange(1000) + 0.5) / 1000, 6) * 2.0  # chi-square_6 samples, covariances 2x small
    s, feasible = goal_scale(light, 6)
    assert feasible and s == pytest.approx(2.0, rel=0.03)
    # heavy tails: 90 % of errors at NEES 1, 10 % at 300. ANEES/6 = 5.15: s in [4.12, 6.44] keeps it in its goal;
    # coverage needs s * 12.59 between the 90 % and 98 % quantiles (30.9 interpolated, 300): s in [2.45, 23.8]
    heavy = np.r_[np.ones(900), np.full(100, 300.0)]
    s, feasible = goal_scale(heavy, 6)
    assert feasible and s == pytest.approx(np.sqrt(heavy.mean() / 6 / 1.25 * heavy.mean() / 6 / 0.8), rel=1e-12)
    # 85 % at NEES 1, 15 % at 300: coverage >= 0.90 needs s >= 300 / 12.59 = 23.8 while ANEES/6 >= 0.8 needs
    # s <= 45.9 / 6 / 0.8 = 9.56: no s meets both, and s is the geometric midpoint of the gap
    heavier = np.r_[np.ones(850), np.full(150, 300.0)]
    s, feasible = goal_scale(heavier, 6)
    assert not feasible and s == pytest.approx(np.sqrt(300.0 / k95 * heavier.mean() / 6 / 0.8), rel=1e-9)
    with pytest.raises(ValueError, match="no NEES values"):
        goal_scale(np.zeros(0), 6)
