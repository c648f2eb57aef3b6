"""Priors that restart the smoother: zero error at the state, information = inverse covariance, exact Jacobians."""
from __future__ import annotations

import gtsam
import numpy as np

from hybrid_tio.factors.smoother import B, KeyState, V, X, prior_factors, state_values
from tests.support.jacobians import assert_factor_jacobians, factor_jacobians


def _spd(rng: np.random.Generator, n: int, scale: float) -> np.ndarray:
    A = rng.normal(size=(n, n)) * scale
    return A @ A.T + scale**2 * np.eye(n)


def test_priors_at_their_state_and_away_from_it(rng):
    T = np.eye(4)
    T[:3, :3] = gtsam.Rot3.Expmap(rng.normal(size=3)).matrix()
    T[:3, 3] = rng.normal(size=3)
    bias = gtsam.imuBias.ConstantBias(rng.normal(size=3) * 0.1, rng.normal(size=3) * 0.01)
    state = KeyState(0, T, rng.normal(size=3), bias)
    covs = [_spd(rng, 6, 0.1), _spd(rng, 3, 0.2), _spd(rng, 6, 0.01)]
    graph = prior_factors(7, state, *covs)
    values = state_values(7, state)
    assert graph.size() == 3 and graph.error(values) < 1e-30  # Pose3 round trip: zero up to rounding
    at_state = {X(7): values.atPose3(X(7)), V(7): values.atVector(V(7)), B(7): values.atConstantBias(B(7))}
    for i, cov in enumerate(covs):
        (A,), _ = factor_jacobians(graph.at(i), at_state)
        np.testing.assert_allclose(A.T @ A, np.linalg.inv(cov), rtol=1e-9)  # whitened: information matrix
    moved = {X(7): at_state[X(7)].retract(rng.normal(size=6) * 0.2), V(7): at_state[V(7)] + rng.normal(size=3),
             B(7): at_state[B(7)].retract(rng.normal(size=6) * 0.1)}
    for i in range(3):
        assert_factor_jacobians(graph.at(i), moved)
