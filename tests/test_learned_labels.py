"""Labels and covariance conversion: round trips, no wrap-around through +-180 deg, exact linearisation."""
from __future__ import annotations

import numpy as np

from hybrid_tio.core.conventions import R_from_euler, conjugate_relative_pose, inv_T, make_T, se3_log, so3_exp
from hybrid_tio.core.trajectory import Trajectory
from hybrid_tio.learned.covariance import label_cov_to_gtsam
from hybrid_tio.learned.labels import T_from_label, label_from_T, labels_between

R_BC = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def test_label_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(20):
        y = np.concatenate([rng.normal(size=3), rng.uniform(-1.2, 1.2, 3)])
        np.testing.assert_allclose(label_from_T(T_from_label(y)), y, atol=1e-12)


def test_turn_through_180_deg_has_no_wrap():
    # absolute yaw goes 150 -> 210 deg (through +-180) in 10-deg steps while moving forward
    yaws = np.radians(np.arange(150, 211, 10))
    poses = np.stack([make_T(R_from_euler([0.0, 0.0, y]), [np.cos(y), np.sin(y), 0.0]) for y in yaws])
    gt = Trajectory(np.arange(len(yaws), dtype=float), poses)
    y = labels_between(gt, np.arange(len(yaws) - 1, dtype=float), np.arange(1, len(yaws), dtype=float), np.eye(4))
    np.testing.assert_allclose(y[:, 5], np.radians(10.0), atol=1e-9)
    np.testing.assert_allclose(y[:, 3:5], 0.0, atol=1e-9)
    # in a forward camera frame the same turn is a constant rotation about -y, still with no jump
    yc = labels_between(gt, np.arange(len(yaws) - 1, dtype=float), np.arange(1, len(yaws), dtype=float),
                        make_T(R_BC, [0.1, 0, 0]))
    np.testing.assert_allclose(yc[:, 4], -np.radians(10.0), atol=1e-9)


def test_label_covariance_to_gtsam_is_the_exact_linearisation():
    rng = np.random.default_rng(3)
    y = np.array([0.2, -0.05, 0.4, 0.05, -0.1, 0.3])
    A = rng.normal(size=(6, 6)) * 0.05
    cov_y = A @ A.T + 1e-4 * np.eye(6)
    T_bc = make_T(R_BC @ so3_exp([0.02, 0.01, -0.03]), [0.1, 0.02, 0.05])
    T_cam = T_from_label(y)
    T_body = conjugate_relative_pose(T_cam, T_bc)
    # numerical Jacobian of the body's GTSAM tangent error w.r.t. the label
    J = np.zeros((6, 6))
    h = 1e-6
    for i in range(6):
        d = np.zeros(6)
        d[i] = h
        xp = se3_log(inv_T(T_body) @ conjugate_relative_pose(T_from_label(y + d), T_bc))
        xm = se3_log(inv_T(T_body) @ conjugate_relative_pose(T_from_label(y - d), T_bc))
        J[:, i] = (xp - xm) / (2 * h)
    np.testing.assert_allclose(label_cov_to_gtsam(cov_y, T_cam, y[3:], T_bc), J @ cov_y @ J.T, rtol=1e-6, atol=1e-10)
