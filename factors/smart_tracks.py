"""KLT tracks as GTSAM smart projection factors over keyframe poses, shared by the VIO baseline
(``factors/vio.py``) and the graph's camera source (``factors/graph/camera_source.py``).

Each track with at least ``min_track_keyframes`` keyframe observations is one
``SmartProjectionPoseFactorCal3_S2`` on the body poses ``X(k)`` (``body_P_sensor`` = the camera's
``T_body_sensor``; a linearisation mode, ZERO_ON_DEGENERACY, landmark distance and outlier limits). A track
that gains an observation gets a new factor and its old one is removed through the smoother's ``factorsToRemove`` (the
caller passes :meth:`SmartTracks.observe`'s removal slots to the update and the update's new factor indices
to :meth:`SmartTracks.placed`; GTSAM issue #1976: a smart factor cannot be changed in place). A track is
frozen once its first keyframe nears the end of the window, so that no update removes or references a
factor or key the smoother has marginalised.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import gtsam
import numpy as np

from hybrid_tio.core.sensors import CameraSensor

Linearization = Literal["HESSIAN", "JACOBIAN_SVD", "JACOBIAN_Q"]
"""GTSAM's smart-factor linearisation modes: HESSIAN (Kimera's) gives a Schur-complemented Hessian factor, the
JACOBIAN modes a Jacobian factor on the null space of the point."""


@dataclass(frozen=True)
class SmartFactorSettings:
    """Smart-factor noise and limits (the VIO's ``VioConfig`` fields of the same names)."""

    pixel_sigma: float
    """Pixel noise, px."""
    landmark_distance_threshold: float
    """Landmarks triangulated farther than this are degenerate, m."""
    outlier_threshold_frac: float
    """Dynamic outlier rejection threshold, fraction of the image width."""
    min_track_keyframes: int
    """Keyframe observations before a track's factor enters the graph."""
    linearization: Linearization = "HESSIAN"
    """Linearisation mode of the factors."""
    refresh_keyframes: int = 1
    """A growing track's factor is rebuilt once it has this many observations more than the factor holds (1: at
    every keyframe); a track that ends gets its last observations in one final rebuild."""


def smart_params(s: SmartFactorSettings, width: int) -> gtsam.SmartProjectionParams:
    """Kimera-like smart-factor settings (outlier threshold scaled to the image width, px)."""
    p = gtsam.SmartProjectionParams()
    p.setLinearizationMode(getattr(gtsam.LinearizationMode, s.linearization))
    p.setDegeneracyMode(gtsam.DegeneracyMode.ZERO_ON_DEGENERACY)
    p.setLandmarkDistanceThreshold(s.landmark_distance_threshold)
    p.setDynamicOutlierRejectionThreshold(s.outlier_threshold_frac * width)
    return p


@dataclass
class Track:
    """One feature track's keyframe observations and its factor in the smoother."""

    obs: list[tuple[int, np.ndarray]] = field(default_factory=list)
    """(keyframe index, pixel) observations."""
    slot: int | None = None
    """Index of its smart factor in the smoother's graph."""
    frozen: bool = False
    """No more observations: its first keyframe is about to leave the window."""
    built: int = 0
    """Observations in its factor (0: none yet)."""


class SmartTracks:
    """The tracks of one camera and their smart factors (see module doc).

    ``key`` maps a keyframe index to its pose key (``X(k)``); ``max_factors`` caps the factors (re)built per
    keyframe: the longest tracks first (ties by track id), None for no cap."""

    def __init__(self, cam: CameraSensor, settings: SmartFactorSettings, key: Callable[[int], int],
                 max_factors: int | None = None):
        fx, fy, cx, cy = cam.intrinsics
        self.K = gtsam.Cal3_S2(fx, fy, 0.0, cx, cy)
        self.body_P_cam = gtsam.Pose3(cam.T_body_sensor)
        self.params = smart_params(settings, cam.width)
        self.noise = gtsam.noiseModel.Isotropic.Sigma(2, settings.pixel_sigma)
        self.settings, self.key, self.max_factors = settings, key, max_factors
        self.tracks: dict[int, Track] = {}
        self._placed: list[int] = []

    def reset(self) -> None:
        """Forget every track (the window restarted: its factors are gone with it)."""
        self.tracks, self._placed = {}, []

    def factor(self, tr: Track) -> gtsam.SmartProjectionPoseFactorCal3_S2:
        """The smart factor of ``tr``'s observations."""
        f = gtsam.SmartProjectionPoseFactorCal3_S2(self.noise, self.K, self.body_P_cam, self.params)
        for k, z in tr.obs:
            f.add(gtsam.Point2(*z), self.key(k))
        return f

    def observe(self, graph: gtsam.NonlinearFactorGraph, k: int, ids: np.ndarray, pts: np.ndarray,
                in_window: Callable[[int], bool]) -> list[int]:
        """Record keyframe ``k``'s features (track ids, pixels) and add the (re)built factors to ``graph``;
        ``in_window(j)``: keyframe ``j`` may still be referenced. Returns the smoother slots to remove
        (the replaced factors). Tracks not seen at ``k`` end with a final rebuild when their factor lacks
        observations (``refresh_keyframes`` > 1) and its keys are still in the window; they keep that factor."""
        s = self.settings
        grown = []
        for tid, pt in zip(ids.tolist(), pts):
            tr = self.tracks.setdefault(tid, Track())
            if tr.frozen:
                continue
            if not in_window(tr.obs[0][0] if tr.obs else k):
                tr.frozen = True
                continue
            tr.obs.append((k, np.asarray(pt, np.float64)))
            n = len(tr.obs)
            if n >= s.min_track_keyframes and (not tr.built or n - tr.built >= s.refresh_keyframes):
                grown.append(tid)
        alive = set(ids.tolist())
        ended = [tid for tid, tr in self.tracks.items() if tid not in alive and not tr.frozen
                 and len(tr.obs) >= s.min_track_keyframes and tr.built < len(tr.obs) and in_window(tr.obs[0][0])
                 ] if s.refresh_keyframes > 1 else []
        grown = ended + grown
        if self.max_factors is not None:
            grown = sorted(grown, key=lambda t: (-len(self.tracks[t].obs), t))[: self.max_factors]
        remove = [self.tracks[t].slot for t in grown if self.tracks[t].slot is not None]
        for tid in grown:
            tr = self.tracks[tid]
            graph.add(self.factor(tr))
            tr.built = len(tr.obs)
        self._placed = grown
        self.tracks = {tid: tr for tid, tr in self.tracks.items() if tid in alive}
        return remove

    def placed(self, slots: list[int]) -> None:
        """The smoother slots of the factors the last ``observe`` added, in their order in its graph."""
        for tid, slot in zip(self._placed, slots, strict=True):
            if tid in self.tracks:
                self.tracks[tid].slot = int(slot)
        self._placed = []

    def pending(self) -> int:
        """Factors added by the last ``observe`` and not yet placed."""
        return len(self._placed)

    def live_slots(self) -> list[int]:
        """Slots of the factors of live, unfrozen tracks (safe to remove now)."""
        return [tr.slot for tr in self.tracks.values() if tr.slot is not None and not tr.frozen]
