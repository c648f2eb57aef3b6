"""The IMU's prediction of a relative pose and its covariance, for gating measurements honestly.

A relative pose measured from key ``i`` to a new key ``j`` is compared with ``T_i^-1 T_j``, where
``T_j`` is the preintegrated IMU (``pim``) predicted from the newest key in the window (``prev``: pose
T_world_body, world velocity m s^-1, bias). Its covariance, in the right tangent at the prediction
(GTSAM order [rotation rad, translation m], the space of a ``BetweenFactorPose3`` error), has two parts:

* the uncertainty of the states it starts from, ``J P J^T``, with ``P`` their joint marginal in the
  window and ``J`` the Jacobian of the prediction (central differences on GTSAM's own ``predict``);
* the preintegration noise, ``pim.preintMeasCov()``'s [rotation, position] block, the position part
  rotated from key ``prev``'s frame into ``j``'s.

Both are independent, so the innovation ``Log(T_meas^-1 T_pred)`` of a measurement with covariance
``R`` has covariance ``R + J P J^T + Q`` to first order.
"""
from __future__ import annotations

import gtsam
import numpy as np

STEP = 1e-6
"""Central-difference step on every tangent coordinate (rad, m, m s^-1, bias units)."""


def predicted_relative_pose(pim: gtsam.PreintegratedCombinedMeasurements, pose_prev: np.ndarray,
                            vel_prev: np.ndarray, bias_prev: gtsam.imuBias.ConstantBias,
                            pose_i: np.ndarray | None = None,
                            joint_cov: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(T_pred (4x4), covariance (6x6))`` of the relative pose from key ``i`` to the predicted key.

    ``pose_i`` is key ``i``'s pose, or None when ``i`` is ``prev`` itself. ``joint_cov`` is the joint
    marginal of the states the prediction starts from, in the order [X_i (6, only with ``pose_i``),
    X_prev (6), V_prev (3), B_prev (6: accel, gyro)]; None counts only the preintegration noise.
    """
    x0 = np.zeros((6 if pose_i is not None else 0) + 15)

    def predict(x: np.ndarray) -> gtsam.Pose3:
        off = 6 if pose_i is not None else 0
        X_prev = gtsam.Pose3(pose_prev).compose(gtsam.Pose3.Expmap(x[off:off + 6]))
        v = np.asarray(vel_prev, dtype=np.float64) + x[off + 6:off + 9]
        b = gtsam.imuBias.ConstantBias(bias_prev.accelerometer() + x[off + 9:off + 12],
                                       bias_prev.gyroscope() + x[off + 12:off + 15])
        T_j = pim.predict(gtsam.NavState(X_prev, v), b).pose()
        X_i = gtsam.Pose3(pose_i).compose(gtsam.Pose3.Expmap(x[:6])) if pose_i is not None else X_prev
        return X_i.between(T_j)

    T0 = predict(x0)
    cov = _preintegration_pose_cov(pim)
    if joint_cov is not None:
        J = np.empty((6, len(x0)))
        for c in range(len(x0)):
            d = np.zeros(len(x0))
            d[c] = STEP
            ahead, behind = T0.between(predict(d)), T0.between(predict(-d))
            J[:, c] = (gtsam.Pose3.Logmap(ahead) - gtsam.Pose3.Logmap(behind)) / (2 * STEP)
        cov = cov + J @ joint_cov @ J.T
    return T0.matrix(), 0.5 * (cov + cov.T)


def _preintegration_pose_cov(pim: gtsam.PreintegratedCombinedMeasurements) -> np.ndarray:
    """Preintegration noise of the predicted pose in its right tangent: [dtheta, dR^T dp] (GTSAM's
    preintegrated position error is in the start key's frame)."""
    Q = np.asarray(pim.preintMeasCov())[:6, :6]
    M = np.eye(6)
    M[3:, 3:] = pim.deltaRij().matrix().T
    return M @ Q @ M.T
