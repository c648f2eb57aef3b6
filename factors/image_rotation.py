"""Camera rotation between frames from the images alone (global image shift), for time-offset search.

The learned network reads the IMU itself, so its rotations follow the IMU's clock and cannot reveal a
camera-IMU offset. This estimate uses only pixels: the per-pixel temporal mean (fixed-pattern noise,
vignetting and stripes, which do not move with the scene) is removed, then the global shift between
two frames comes from phase correlation. For small rotations of an OpenCV camera, a rotation
``theta_y`` about its y axis shifts the image by ``du = -fx theta_y`` and ``theta_x`` about x by
``dv = fy theta_x``; roll about the optical axis is not observed (left at 0, with a large variance).
"""
from __future__ import annotations

import cv2
import numpy as np

from hybrid_tio.core.conventions import conjugate_relative_pose, make_T, so3_exp
from hybrid_tio.core.relpose import RelativePose
from hybrid_tio.core.sequence import ImageStream
from hybrid_tio.core.sensors import CameraSensor

MAX_FRAMES_FOR_MEAN = 400
"""Frames averaged (evenly spread) for the fixed-pattern estimate."""


def _normalised(frames: list[np.ndarray], pattern: np.ndarray, window: np.ndarray) -> list[np.ndarray]:
    out = []
    for f in frames:
        x = f.astype(np.float32) - pattern
        x = (x - x.mean()) / max(float(x.std()), 1e-6)
        out.append(x * window)
    return out


def image_rotations(stream: ImageStream, camera: CameraSensor, stride: int = 1, min_response: float = 0.05) -> list[RelativePose]:
    """Body rotations (translation 0) between frames ``stride`` apart, from global image shifts.

    Pairs whose phase-correlation peak response is below ``min_response`` (no texture, a frozen
    frame) are skipped. Covariances: rotation (0.01 rad)^2 per axis (roll, not observed, is small for the
    platforms here), translation uninformative.
    """
    n = len(stream)
    if n < 2:
        return []
    pick = np.linspace(0, n - 1, min(n, MAX_FRAMES_FOR_MEAN)).round().astype(int)
    pattern = np.mean([stream.load(int(i)).astype(np.float32) for i in pick], axis=0)
    h, w = pattern.shape
    window = cv2.createHanningWindow((w, h), cv2.CV_32F)
    fx, fy = camera.intrinsics[0], camera.intrinsics[1]
    cov_cam = np.diag([1e-4, 1e-4, 1e-4, 1.0, 1.0, 1.0])
    out: list[RelativePose] = []
    prev = _normalised([stream.load(0)], pattern, window)[0]
    for i in range(stride, n, stride):
        cur = _normalised([stream.load(i)], pattern, window)[0]
        (du, dv), response = cv2.phaseCorrelate(prev, cur)
        prev_i, prev = i - stride, cur
        if response < min_response:
            continue
        R_cam = so3_exp(np.array([dv / fy, -du / fx, 0.0]))
        T_body = conjugate_relative_pose(make_T(R_cam, np.zeros(3)), camera.T_body_sensor)
        out.append(RelativePose(int(stream.stamps_ns[prev_i]), int(stream.stamps_ns[i]), T_body, cov_cam))
    return out
