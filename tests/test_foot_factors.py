"""Body-foot separation and foot displacement factors: exact values, the bound's dead zone, and whitened
Jacobians."""
from __future__ import annotations

import gtsam
import numpy as np
import pytest

from hybrid_tio.core.conventions import make_T, so3_exp
from hybrid_tio.factors.foot_factors import (
    anchor_factor,
    bound_error,
    bound_factor,
    displacement_error,
    displacement_factor,
    separation,
)
from tests.support.jacobians import assert_factor_jacobians, whitened_error

X, F, H = gtsam.symbol_shorthand.X, gtsam.symbol_shorthand.F, gtsam.symbol_shorthand.H
OFFSET, HEIGHT = np.array([0.01, -0.09]), 1.32


def test_separation_is_zero_at_the_anchor_centre_whatever_the_tilt():
    yawed = make_T(so3_exp([0.0, 0.0, np.pi / 2]), [1.0, 2.0, 1.5])
    # yawed 90 deg: body x is world y, body y is world -x; the foot sits 1.32 m below
    foot = np.array([1.0 + 0.09, 2.0 + 0.01, 1.5 - HEIGHT])
    np.testing.assert_allclose(separation(yawed, foot, OFFSET, HEIGHT)[0], 0.0, atol=1e-15)
    tilted = make_T(so3_exp([0.0, 0.0, np.pi / 2]) @ so3_exp([0.2, 0.0, 0.0]), [1.0, 2.0, 1.5])
    d = separation(tilted, foot, OFFSET, HEIGHT)[0]
    assert d[2] == 0.0  # the offset stays horizontal, the height world-vertical
    np.testing.assert_allclose(d[:2], [0.09 - 0.09 * np.cos(0.2), 0.0], atol=1e-15)


def test_bound_is_zero_inside_and_the_excess_outside():
    e_in, g_in = bound_error(np.array([0.1, 0.1, 0.2]), 0.3)
    assert e_in == 0.0 and not g_in.any()
    e, g = bound_error(np.array([0.3, 0.4, 0.0]), 0.3)
    np.testing.assert_allclose(e, 0.2, rtol=1e-15)
    np.testing.assert_allclose(g, [0.6, 0.8, 0.0], rtol=1e-15)


def _values(body: np.ndarray, foot: np.ndarray) -> dict:
    return {X(0): gtsam.Pose3(body), F(0): np.asarray(foot, float)}


def test_factor_errors_are_the_whitened_separation():
    body = make_T(so3_exp([0.05, -0.03, 0.7]), [1.0, -2.0, 1.4])
    foot = np.array([1.3, -1.9, 0.05])
    d = separation(body, foot, OFFSET, HEIGHT)[0]
    sig = np.array([0.06, 0.06, 0.02])
    np.testing.assert_allclose(whitened_error(anchor_factor(X(0), F(0), OFFSET, HEIGHT, sig), _values(body, foot)),
                               d / sig, rtol=1e-12)
    bound = bound_factor(X(0), F(0), OFFSET, HEIGHT, 0.1, 0.01)
    np.testing.assert_allclose(whitened_error(bound, _values(body, foot)), [(np.linalg.norm(d) - 0.1) / 0.01],
                               rtol=1e-12)
    inside = bound_factor(X(0), F(0), OFFSET, HEIGHT, 1.0, 0.01)
    np.testing.assert_allclose(whitened_error(inside, _values(body, foot)), [0.0])


def test_whitened_jacobians_match_central_differences():
    body = make_T(so3_exp([0.05, -0.03, 0.7]), [1.0, -2.0, 1.4])
    foot = np.array([1.3, -1.9, 0.05])
    values = _values(body, foot)
    assert_factor_jacobians(anchor_factor(X(0), F(0), OFFSET, HEIGHT, np.array([0.06, 0.06, 0.02])), values)
    assert_factor_jacobians(bound_factor(X(0), F(0), OFFSET, HEIGHT, 0.1, 0.01), values)
    assert_factor_jacobians(bound_factor(X(0), F(0), OFFSET, HEIGHT, 1.0, 0.01), values)  # dead zone: all zero


def test_displacement_error_rotates_the_zupt_displacement_by_the_heading():
    # a 1 m step along the ZUPT frame's x, 5 cm down, under a 90 deg heading: world +y
    e, J = displacement_error(np.array([1.0, 2.0, 0.0]), np.array([1.0, 3.0, -0.05]), np.pi / 2,
                              np.array([1.0, 0.0, -0.05]))
    np.testing.assert_allclose(e, 0.0, atol=1e-15)
    np.testing.assert_allclose(J[:, 0], [1.0, 0.0, 0.0], atol=1e-15)  # turning further left swings the step to -x
    factor = displacement_factor(F(0), F(1), H(1), np.array([1.0, 0.0, -0.05]), np.diag([0.01, 0.04, 0.0025]))
    values = {F(0): np.array([1.0, 2.0, 0.0]), F(1): np.array([1.2, 2.9, -0.02]), H(1): gtsam.Rot2(np.pi / 2)}
    np.testing.assert_allclose(whitened_error(factor, values), [0.2 / 0.1, -0.1 / 0.2, 0.03 / 0.05], rtol=1e-12)


def test_displacement_huber_kernel_is_linear_beyond_its_width():
    d, cov = np.array([1.0, 0.0, -0.05]), np.diag([0.01, 0.04, 0.0025])
    values = gtsam.Values()
    values.insert(F(0), np.array([1.0, 2.0, 0.0]))
    values.insert(F(1), np.array([1.2, 2.9, -0.02]))
    values.insert(H(1), gtsam.Rot2(np.pi / 2))
    r = np.linalg.norm([0.2 / 0.1, -0.1 / 0.2, 0.03 / 0.05])  # the whitened norm of the test above, 2.147
    assert displacement_factor(F(0), F(1), H(1), d, cov).error(values) == pytest.approx(r**2 / 2, rel=1e-12)
    huber = displacement_factor(F(0), F(1), H(1), d, cov, huber_k=1.345)
    assert huber.error(values) == pytest.approx(1.345 * r - 1.345**2 / 2, rel=1e-12)
    inside = displacement_factor(F(0), F(1), H(1), d, cov, huber_k=3.0)  # r < k: the Gaussian's value
    assert inside.error(values) == pytest.approx(r**2 / 2, rel=1e-12)


def test_displacement_jacobians_match_central_differences():
    cov = np.array([[0.01, 0.002, 0.0], [0.002, 0.02, 0.001], [0.0, 0.001, 0.004]])
    factor = displacement_factor(F(0), F(1), H(1), np.array([0.8, -0.6, 0.03]), cov)
    values = {F(0): np.array([1.0, 2.0, 0.0]), F(1): np.array([1.5, 2.9, -0.02]), H(1): gtsam.Rot2(0.4)}
    assert_factor_jacobians(factor, values)
