"""The numerical-Jacobian helper itself: known answers on Pose3 and vectors, and it catches a wrong Jacobian."""
from __future__ import annotations

import gtsam
import numpy as np
import pytest

from tests.support.jacobians import assert_factor_jacobians, local, numerical_jacobian, retract

V = gtsam.symbol_shorthand.V


def _pose(rng: np.random.Generator) -> gtsam.Pose3:
    return gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(size=3)), rng.normal(size=3))


def test_inverse_jacobian_is_minus_the_adjoint(rng):
    p = _pose(rng)
    np.testing.assert_allclose(numerical_jacobian(lambda q: q.inverse(), p), -p.AdjointMap(), atol=1e-8)


def test_retract_and_local_are_inverse_on_every_supported_value(rng):
    bias = gtsam.imuBias.ConstantBias(rng.normal(size=3), rng.normal(size=3))
    pose, vector = _pose(rng), rng.normal(size=3)
    for x, d in [(pose, rng.normal(size=6) * 0.1), (bias, rng.normal(size=6)), (vector, rng.normal(size=3))]:
        np.testing.assert_allclose(local(x, retract(x, d)), d, atol=1e-12)


def _square_factor(jacobian_scale: float) -> gtsam.CustomFactor:
    """Error x**2 (element-wise) on a 3-vector, with its Jacobian scaled by ``jacobian_scale``."""
    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        x = values.atVector(this.keys()[0])
        if H is not None:
            H[0] = np.diag(2.0 * x) * jacobian_scale
        return x**2

    return gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(3, 0.1), [V(0)], error)


def test_a_correct_jacobian_passes_and_a_one_percent_error_is_caught():
    x = {V(0): np.array([1.0, -2.0, 3.0])}
    assert_factor_jacobians(_square_factor(1.0), x)
    with pytest.raises(AssertionError, match="key"):
        assert_factor_jacobians(_square_factor(1.01), x)
