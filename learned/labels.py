"""Network labels: the thermal camera's relative pose ``T_c(k-1)^-1 T_c(k)`` as ``[t (m), euler (rad)]``.

Convention (``hybrid_tio.core.conventions``): translation of the relative pose in the camera frame
at k-1, metres; rotation as Euler ``[roll, pitch, yaw]`` with ``R = Rz(yaw) Ry(pitch) Rx(roll)``,
radians. Labels are relative rotations between frames about 0.2 s apart, so they stay far from the
+-180 deg wrap and the +-90 deg pitch singularity however far the platform has turned in total.
"""

from __future__ import annotations

import numpy as np

from hybrid_tio.core.conventions import R_from_euler, euler_from_R, inv_T, make_T
from hybrid_tio.core.trajectory import Trajectory, interpolate_poses


def label_from_T(T_rel: np.ndarray) -> np.ndarray:
    """4x4 relative pose -> label ``[tx, ty, tz, roll, pitch, yaw]`` (m, rad)."""
    return np.concatenate([T_rel[:3, 3], euler_from_R(T_rel[:3, :3])])


def T_from_label(y: np.ndarray) -> np.ndarray:
    """Label ``[t, euler]`` -> 4x4 relative pose."""
    y = np.asarray(y, dtype=np.float64)
    return make_T(R_from_euler(y[3:6]), y[:3])


def camera_relative_poses(gt: Trajectory, t0_s: np.ndarray, t1_s: np.ndarray, T_body_cam: np.ndarray) -> np.ndarray:
    """(N, 4, 4) camera motions ``T_c(t0)^-1 T_c(t1)`` from interpolated body ground truth.

    ``T_world_cam = T_world_body T_body_cam``, so the camera motion is
    ``T_body_cam^-1 (T_wb(t0)^-1 T_wb(t1)) T_body_cam``.
    """
    P0 = interpolate_poses(gt, t0_s)
    P1 = interpolate_poses(gt, t1_s)
    C = inv_T(T_body_cam)
    return np.einsum("ij,njk,nkl,lm->nim", C, inv_T(P0), P1, T_body_cam)


def labels_between(gt: Trajectory, t0_s: np.ndarray, t1_s: np.ndarray, T_body_cam: np.ndarray) -> np.ndarray:
    """(N, 6) labels of the camera motion between ``t0_s`` and ``t1_s``."""
    return np.stack([label_from_T(T) for T in camera_relative_poses(gt, t0_s, t1_s, T_body_cam)])
