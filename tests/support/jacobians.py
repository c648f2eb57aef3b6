"""Numerical Jacobians on GTSAM manifolds, in the spirit of GTSAM's ``EXPECT_CORRECT_FACTOR_JACOBIANS``.

A value is a ``gtsam.Pose3``, ``gtsam.Rot3``, ``gtsam.imuBias.ConstantBias`` (anything with ``retract`` and
``localCoordinates``) or a NumPy vector (a Euclidean manifold). Perturbations are in the value's tangent space:
``[rotation (rad), translation (m)]`` for ``Pose3``, ``[accelerometer, gyroscope]`` for a bias, as in GTSAM.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import gtsam
import numpy as np


def retract(x: Any, d: np.ndarray) -> Any:
    """``x`` moved by the tangent vector ``d``."""
    if isinstance(x, np.ndarray):
        return x + d
    return x.retract(d)


def local(x: Any, y: Any) -> np.ndarray:
    """Tangent vector from ``x`` to ``y`` (the inverse of ``retract``)."""
    if isinstance(x, np.ndarray):
        return np.asarray(y, dtype=np.float64) - x
    return np.asarray(x.localCoordinates(y))


def dim(x: Any) -> int:
    """Tangent-space dimension of ``x``."""
    return len(x) if isinstance(x, np.ndarray) else len(x.localCoordinates(x))


def numerical_jacobian(fn: Callable[[Any], Any], x: Any, delta: float = 1e-5) -> np.ndarray:
    """Central-difference Jacobian of ``fn`` at ``x``: column i is ``local(fn(x), fn(x + delta e_i)) -
    local(fn(x), fn(x - delta e_i))`` over ``2 delta``, so ``fn`` may return a vector or a manifold value."""
    y0 = fn(x)
    n = dim(x)
    cols = []
    for i in range(n):
        d = np.zeros(n)
        d[i] = delta
        cols.append((local(y0, fn(retract(x, d))) - local(y0, fn(retract(x, -d)))) / (2.0 * delta))
    return np.stack(cols, axis=-1)


def _values(values: Mapping[int, Any]) -> gtsam.Values:
    out = gtsam.Values()
    for key, value in values.items():
        out.insert(key, value)
    return out


def whitened_error(factor: gtsam.NoiseModelFactor, values: Mapping[int, Any]) -> np.ndarray:
    """The factor's whitened error ``Sigma^-1/2 e(x)`` at ``values`` (key -> value)."""
    return np.asarray(factor.noiseModel().whiten(factor.unwhitenedError(_values(values))))


def factor_jacobians(factor: gtsam.NoiseModelFactor, values: Mapping[int, Any],
                     delta: float = 1e-5) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """(analytic, numerical) whitened Jacobians of ``factor`` with respect to each of its keys, in key order.

    The analytic ones come from ``factor.linearize``; the numerical ones from central differences of the
    whitened error, perturbing one key's value on its manifold while the others stay put. Only Gaussian noise
    models compare: a robust kernel reweights the linearised system by the residual's weight.
    """
    if isinstance(factor.noiseModel(), gtsam.noiseModel.Robust):
        raise TypeError("factor_jacobians needs a Gaussian noise model, not a robust one")
    A, _ = factor.linearize(_values(values)).jacobian()
    analytic, numerical, col = [], [], 0
    for key in factor.keys():  # noqa: SIM118 (a GTSAM KeyVector, not a dict)
        n = dim(values[key])
        analytic.append(A[:, col:col + n])
        col += n
        numerical.append(numerical_jacobian(lambda x, key=key: whitened_error(factor, {**values, key: x}),
                                            values[key], delta))
    return analytic, numerical


def assert_factor_jacobians(factor: gtsam.NoiseModelFactor, values: Mapping[int, Any], delta: float = 1e-5,
                            atol: float = 1e-6, rtol: float = 1e-5) -> None:
    """Every analytic whitened Jacobian of ``factor`` at ``values`` equals its central-difference estimate."""
    analytic, numerical = factor_jacobians(factor, values, delta)
    for key, a, n in zip(factor.keys(), analytic, numerical, strict=True):
        np.testing.assert_allclose(a, n, atol=atol, rtol=rtol, err_msg=f"Jacobian with respect to key {key}")
