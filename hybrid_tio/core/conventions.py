"""Frames, units, time and SE(3) conventions of hybrid-tio: the one module every other module uses.

Pinned conventions
------------------
* Body frame = the body IMU's frame.
* Camera frames follow OpenCV: x right, y down, z forward.
* ``T_a_b`` (4x4, homogeneous) maps coordinates in frame b to frame a: ``p_a = T_a_b @ p_b``.
* World is z-up; gravity is ``GRAVITY_W = [0, 0, -GRAVITY]`` in m s^-2.
* Time is int64 nanoseconds in CSVs and file names, float seconds in TUM files.
* Pose tangent vectors follow GTSAM's ``Pose3`` order ``[rotation (rad), translation (m)]``;
  ``se3_log``/``se3_exp`` equal ``gtsam.Pose3.Logmap``/``Expmap`` (the pip wheel uses the full
  exponential map as its retraction, so ``BetweenFactorPose3`` errors are ``se3_log``).
* Network labels use ``[translation (m), euler (rad)]``, Euler angles are intrinsic Z-Y-X
  (yaw, pitch, roll), stored in the order ``[roll, pitch, yaw]``; see ``euler_from_R``.
* Quaternions are ``[qx, qy, qz, qw]`` (w last) as in TUM files.
"""
from __future__ import annotations

import math

import numpy as np

GRAVITY: float = 9.80665
"""Standard gravity magnitude, m s^-2."""
GRAVITY_W: np.ndarray = np.array([0.0, 0.0, -GRAVITY])
"""Gravity vector in the z-up world frame, m s^-2."""
NS_PER_S: int = 1_000_000_000
"""Nanoseconds per second."""

ROT = slice(0, 3)
"""Rotation block of a GTSAM-ordered 6-vector / 6x6 matrix."""
TRANS = slice(3, 6)
"""Translation block of a GTSAM-ordered 6-vector / 6x6 matrix."""

# Permutation between [translation, rotation] (network) and [rotation, translation] (GTSAM) order.
P_TR_TO_RT: np.ndarray = np.block([[np.zeros((3, 3)), np.eye(3)], [np.eye(3), np.zeros((3, 3))]])
"""``x_rt = P_TR_TO_RT @ x_tr``; it is its own inverse."""


# --------------------------------------------------------------------------------------- time
def ns_to_s(t_ns):
    """int64 nanoseconds -> float64 seconds (array or scalar)."""
    return np.asarray(t_ns, dtype=np.int64) / NS_PER_S if np.ndim(t_ns) else int(t_ns) / NS_PER_S


def s_to_ns(t_s):
    """float seconds -> int64 nanoseconds, rounded to the nearest ns."""
    if np.ndim(t_s):
        return np.round(np.asarray(t_s, dtype=np.float64) * NS_PER_S).astype(np.int64)
    return int(round(float(t_s) * NS_PER_S))


# ---------------------------------------------------------------------------------------- SO(3)
def skew(v: np.ndarray) -> np.ndarray:
    """3-vector -> 3x3 skew-symmetric matrix ``[v]x`` with ``[v]x w = v x w``."""
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rotation vector (rad) -> rotation matrix (Rodrigues: ``I + a [w]x + b [w]x^2`` with ``[w]x^2 = w w^T -
    |w|^2 I``). Written on scalars: the strapdown and ZUPT loops call it twice per IMU sample."""
    x, y, z = np.asarray(w, dtype=np.float64).tolist()
    th2 = x * x + y * y + z * z
    if th2 < 1e-16:  # |w| < 1e-8 rad: the series' first terms
        a, b = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        a, b = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    xy, xz, yz = b * x * y, b * x * z, b * y * z
    return np.array([[1.0 - b * (y * y + z * z), xy - a * z, xz + a * y],
                     [xy + a * z, 1.0 - b * (x * x + z * z), yz - a * x],
                     [xz - a * y, yz + a * x, 1.0 - b * (x * x + y * y)]])


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation matrix -> rotation vector (rad), norm in [0, pi]; robust near 0 and pi."""
    R = np.asarray(R, dtype=np.float64)
    c = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    th = float(np.arccos(c))
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if th < 1e-6:
        return 0.5 * v * (1.0 + th**2 / 6.0)
    if np.pi - th < 1e-4:
        # Near pi: the symmetric part is cos(th) I + (1 - cos(th)) a a^T; take the axis from it.
        B = ((R + R.T) / 2.0 - c * np.eye(3)) / (1.0 - c)
        i = int(np.argmax(np.diag(B)))
        a = B[:, i] / np.sqrt(max(B[i, i], 1e-300))
        a /= np.linalg.norm(a)
        if np.dot(a, v) < 0:  # pick the sign consistent with the antisymmetric part
            a = -a
        return th * a
    return th / (2.0 * np.sin(th)) * v


def so3_right_jacobian(w: np.ndarray) -> np.ndarray:
    """Right Jacobian J_r(w) of SO(3): Exp(w + dw) ~ Exp(w) Exp(J_r(w) dw)."""
    th = float(np.linalg.norm(w))
    K = skew(w)
    if th < 1e-6:
        return np.eye(3) - 0.5 * K + K @ K / 6.0
    return np.eye(3) - (1 - np.cos(th)) / th**2 * K + (th - np.sin(th)) / th**3 * K @ K


def _so3_left_jacobian(w: np.ndarray) -> np.ndarray:
    return so3_right_jacobian(-np.asarray(w, dtype=np.float64))


# ---------------------------------------------------------------------------------------- SE(3)
def make_T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Rotation (..., 3, 3) and translation (..., 3) -> homogeneous (..., 4, 4)."""
    R = np.asarray(R, dtype=np.float64)
    T = np.zeros((*R.shape[:-2], 4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def inv_T(T: np.ndarray) -> np.ndarray:
    """Inverse of a homogeneous 4x4 rigid transform (works on stacks (..., 4, 4))."""
    T = np.asarray(T, dtype=np.float64)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def relative_pose(T_w_a: np.ndarray, T_w_b: np.ndarray) -> np.ndarray:
    """Motion from pose a to pose b expressed in a: ``T_a_b = T_w_a^-1 T_w_b``."""
    return inv_T(T_w_a) @ T_w_b


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """GTSAM-ordered tangent vector [rot (rad), trans] -> 4x4 (equals ``gtsam.Pose3.Expmap``)."""
    xi = np.asarray(xi, dtype=np.float64)
    if xi.shape != (6,):
        raise ValueError(f"se3_exp: expected a 6-vector [rot, trans], got shape {xi.shape}")
    w, u = xi[ROT], xi[TRANS]
    return make_T(so3_exp(w), _so3_left_jacobian(w) @ u)


def se3_log(T: np.ndarray) -> np.ndarray:
    """4x4 -> GTSAM-ordered tangent vector [rot (rad), trans] (equals ``gtsam.Pose3.Logmap``)."""
    w = so3_log(T[:3, :3])
    V = _so3_left_jacobian(w)
    return np.concatenate([w, np.linalg.solve(V, T[:3, 3])])


def adjoint(T: np.ndarray) -> np.ndarray:
    """6x6 adjoint in GTSAM order: ``Exp(Ad_T xi) = T Exp(xi) T^-1`` (equals ``Pose3.AdjointMap``)."""
    R, t = T[:3, :3], T[:3, 3]
    A = np.zeros((6, 6))
    A[ROT, ROT] = R
    A[TRANS, TRANS] = R
    A[TRANS, ROT] = skew(t) @ R
    return A


def conjugate_relative_pose(T_rel_s: np.ndarray, T_body_sensor: np.ndarray) -> np.ndarray:
    """Relative motion of a rigidly mounted sensor -> relative motion of the body.

    ``T_rel_body = T_body_sensor @ T_rel_s @ T_body_sensor^-1``.
    """
    return T_body_sensor @ T_rel_s @ inv_T(T_body_sensor)


def conjugate_covariance(cov_rt_s: np.ndarray, T_body_sensor: np.ndarray) -> np.ndarray:
    """Covariance (GTSAM order, tangent at the measurement) of a sensor's relative pose -> body.

    With the right-perturbation model ``T = T_hat Exp(d)``, conjugation by ``X = T_body_sensor``
    maps ``d_body = Ad_X d_sensor``, so ``cov_body = Ad_X cov Ad_X^T``.
    """
    A = adjoint(T_body_sensor)
    return A @ cov_rt_s @ A.T


def cov_tr_to_rt(cov_tr: np.ndarray) -> np.ndarray:
    """6x6 covariance in [translation, rotation] order -> GTSAM [rotation, translation]."""
    return P_TR_TO_RT @ cov_tr @ P_TR_TO_RT.T


def cov_rt_to_tr(cov_rt: np.ndarray) -> np.ndarray:
    """6x6 covariance in GTSAM [rotation, translation] order -> [translation, rotation]."""
    return P_TR_TO_RT @ cov_rt @ P_TR_TO_RT.T


# ------------------------------------------------------------------------- rotation parametrs
def quat_xyzw_from_R(R: np.ndarray) -> np.ndarray:
    """Rotation matrix -> unit quaternion [qx, qy, qz, qw] with qw >= 0."""
    R = np.asarray(R, dtype=np.float64)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = np.array([(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s])
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 1e-300))
        q = np.zeros(4)
        q[i] = 0.25 * s
        q[j] = (R[j, i] + R[i, j]) / s
        q[k] = (R[k, i] + R[i, k]) / s
        q[3] = (R[k, j] - R[j, k]) / s
    q /= np.linalg.norm(q)
    return q if q[3] >= 0 else -q


def R_from_quat_xyzw(q: np.ndarray) -> np.ndarray:
    """Quaternion [qx, qy, qz, qw] (normalised here) -> rotation matrix; (..., 4) -> (..., 3, 3). A zero or
    non-finite quaternion is refused (ValueError) rather than turned into NaN."""
    q = np.asarray(q, dtype=np.float64)
    four = q.ndim > 0 and q.shape[-1] == 4
    norm = np.linalg.norm(q, axis=-1, keepdims=True) if four else None
    if not four or not np.all(np.isfinite(norm)) or np.any(norm < 1e-12):
        raise ValueError(f"R_from_quat_xyzw: expected non-zero finite 4-vectors, got {q!r}")
    x, y, z, w = np.moveaxis(q / norm, -1, 0)
    R = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
                  2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
                  2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1)
    return R.reshape(*q.shape[:-1], 3, 3)


def euler_from_R(R: np.ndarray) -> np.ndarray:
    """Rotation matrix -> [roll, pitch, yaw] (rad), with R = Rz(yaw) Ry(pitch) Rx(roll).

    Relative rotations between network frames are small (< 90 deg), far from the pitch = +-90 deg
    singularity, and each angle lives in (-pi, pi]: a relative turn through +-180 deg maps to a
    continuous small value because the label is the *relative* rotation, never an absolute angle.
    """
    R = np.asarray(R, dtype=np.float64)
    pitch = np.arcsin(np.clip(-R[2, 0], -1.0, 1.0))
    roll = np.arctan2(R[2, 1], R[2, 2])
    yaw = np.arctan2(R[1, 0], R[0, 0])
    return np.array([roll, pitch, yaw])


def R_from_euler(rpy: np.ndarray) -> np.ndarray:
    """[roll, pitch, yaw] (rad) -> R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def euler_rate_jacobian(rpy: np.ndarray) -> np.ndarray:
    """d(rpy)/d(rotation vector) at ``R_from_euler(rpy)`` for a right perturbation R Exp(dw).

    Used to map a covariance over [t, euler] (network output) into [t, rotation-vector] space.
    """
    r, p, _ = rpy
    cr, sr, cp, tp = np.cos(r), np.sin(r), np.cos(p), np.tan(p)
    # Body-rate -> ZYX Euler-rate kinematics.
    return np.array([[1.0, sr * tp, cr * tp], [0.0, cr, -sr], [0.0, sr / cp, cr / cp]])


def gravity_aligned_rotation(accel_mean_b: np.ndarray, yaw: float = 0.0) -> np.ndarray:
    """``R_world_body`` (yaw set to ``yaw``) from a static accelerometer mean (specific force, body).

    A static IMU measures ``f_b = R_wb^T (-GRAVITY_W)``, i.e. it points *up* in the body frame.
    """
    f = np.asarray(accel_mean_b, dtype=np.float64)
    norm = np.linalg.norm(f)
    if f.shape != (3,) or not np.isfinite(norm) or norm < 1e-6:
        raise ValueError(f"gravity_aligned_rotation: expected a non-zero finite specific force (m s^-2), got {f!r}")
    f = f / norm
    roll = np.arctan2(f[1], f[2])
    pitch = np.arctan2(-f[0], np.hypot(f[1], f[2]))
    return R_from_euler(np.array([roll, pitch, yaw]))
