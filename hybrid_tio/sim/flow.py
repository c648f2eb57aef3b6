"""Ground-truth optical flow between two camera poses in a rigid scene (replaces FlowNet pre-training labels)."""
from __future__ import annotations

import numpy as np

from hybrid_tio.core.conventions import inv_T
from hybrid_tio.sim.raycast import camera_rays, cast, matmul3
from hybrid_tio.sim.scene import Scene

OCCLUSION_REL_TOL = 0.02
"""A pixel is occluded in frame 1 when its predicted depth exceeds the depth cast there by more than this fraction
(plus 2 cm)."""


def flow_between(scene: Scene, T_world_cam0: np.ndarray, T_world_cam1: np.ndarray, K: np.ndarray, width: int,
                 height: int, t_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 2) float32 flow in px (du, dv) from frame 0 to frame 1 (scene frozen at ``t_s``), and (H, W) bool valid
    mask: the point seen in frame 0 projects inside frame 1, in front of it, and is not occluded there."""
    hit0 = cast(scene, T_world_cam0, K, width, height, t_s)
    hit1 = cast(scene, T_world_cam1, K, width, height, t_s)
    rays, _ = camera_rays(K, width, height)
    T10 = inv_T(np.asarray(T_world_cam1, np.float64)) @ np.asarray(T_world_cam0, np.float64)
    z0 = hit0.depth.reshape(-1).astype(np.float64)
    finite = np.isfinite(z0)
    X0 = rays.astype(np.float64) * np.where(finite, z0, 1.0)[:, None]
    X1 = matmul3(X0, T10[:3, :3].T) + T10[:3, 3]
    z1 = X1[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u1 = K[0, 0] * X1[:, 0] / z1 + K[0, 2]
        v1 = K[1, 1] * X1[:, 1] / z1 + K[1, 2]
    u0 = rays[:, 0] * K[0, 0] + K[0, 2]
    v0 = rays[:, 1] * K[1, 1] + K[1, 2]
    valid = finite & (z1 > 1e-3) & (u1 > -0.5) & (u1 < width - 0.5) & (v1 > -0.5) & (v1 < height - 0.5)
    iu = np.clip(np.rint(np.where(valid, u1, 0)).astype(np.int64), 0, width - 1)
    iv = np.clip(np.rint(np.where(valid, v1, 0)).astype(np.int64), 0, height - 1)
    seen = hit1.depth[iv, iu].astype(np.float64)
    valid &= z1 <= seen * (1.0 + OCCLUSION_REL_TOL) + 0.02
    flow = np.stack([u1 - u0, v1 - v0], -1)
    flow = np.where(valid[:, None], flow, 0.0)
    return flow.reshape(height, width, 2).astype(np.float32), valid.reshape(height, width)
