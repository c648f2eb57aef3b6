"""Camera rotation between frames from the images alone (global image shift), for time-offset search.

The learned network reads the IMU itself, so its rotations follow the IMU's clock and cannot reveal a
camera-IMU offset. This estimate uses only pixels: a running per-pixel temporal mean (fixed-pattern noise,
vignetting, stripes and the offset drift between NUCs, which do not move with the scene) is removed, then the
global shift between two frames comes from phase correlation. For small rotations of an OpenCV camera, a rotation
``theta_y`` about its y axis shifts the image by ``du = -fx theta_y`` and ``theta_x`` about x by
``dv = fy theta_x``; roll about the optical axis is not observed (left at 0, with a large variance).
"""
from __future__ import annotations

from collections import deque
from collections.abc import Iterator

import cv2
import numpy as np

from hybrid_tio.core.conventions import conjugate_relative_pose, make_T, so3_exp
from hybrid_tio.core.relpose import RelativePose
from hybrid_tio.core.sensors import CameraSensor
from hybrid_tio.core.sequence import ImageStream

PATTERN_WINDOW = 31
"""Frames (centred on each frame, fewer at the ends) averaged for its fixed-pattern estimate. The pattern drifts
between NUCs, and a mean over the whole stream leaves that drift in: once the scene's edges are softened (the
bolometer lag smears them while turning) phase correlation locks onto it and reads shifts near zero
(tests/test_factors_image_rotation.py's misaligned walk then loses its offset)."""


def _pattern_removed(stream: ImageStream) -> Iterator[np.ndarray]:
    """Each frame (float32) minus the mean of the ``PATTERN_WINDOW`` frames around it, streaming (a running sum)."""
    n, half = len(stream), PATTERN_WINDOW // 2
    buf: deque[np.ndarray] = deque()
    total: np.ndarray | None = None
    lo = hi = 0  # buf holds frames [lo, hi)
    for i in range(n):
        while hi < min(n, i + half + 1):
            f = stream.load(hi).astype(np.float32)
            buf.append(f)
            total = f.astype(np.float64) if total is None else total + f
            hi += 1
        while lo < i - half:
            total -= buf.popleft()
            lo += 1
        yield buf[i - lo] - (total / len(buf)).astype(np.float32)


def _normalised(x: np.ndarray, window: np.ndarray) -> np.ndarray:
    x = (x - x.mean()) / max(float(x.std()), 1e-6)
    return x * window


def image_rotations(stream: ImageStream, camera: CameraSensor, stride: int = 1,
                    min_response: float = 0.05) -> list[RelativePose]:
    """Body rotations (translation 0) between frames ``stride`` apart, from global image shifts.

    Pairs whose phase-correlation peak response is below ``min_response`` (no texture, a frozen
    frame) are skipped. Covariances: rotation (0.01 rad)^2 per axis (roll, not observed, is small for the
    platforms here), translation uninformative.
    """
    n = len(stream)
    if n < 2:
        return []
    fx, fy = camera.intrinsics[0], camera.intrinsics[1]
    cov_cam = np.diag([1e-4, 1e-4, 1e-4, 1.0, 1.0, 1.0])
    out: list[RelativePose] = []
    frames = _pattern_removed(stream)
    first = next(frames)
    window = cv2.createHanningWindow((first.shape[1], first.shape[0]), cv2.CV_32F)
    prev = _normalised(first, window)
    for i, x in enumerate(frames, start=1):
        if i % stride:
            continue
        cur = _normalised(x, window)
        (du, dv), response = cv2.phaseCorrelate(prev, cur)
        prev_i, prev = i - stride, cur
        if response < min_response:
            continue
        R_cam = so3_exp(np.array([dv / fy, -du / fx, 0.0]))
        T_body = conjugate_relative_pose(make_T(R_cam, np.zeros(3)), camera.T_body_sensor)
        out.append(RelativePose(int(stream.stamps_ns[prev_i]), int(stream.stamps_ns[i]), T_body, cov_cam))
    return out
