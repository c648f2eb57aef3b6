"""Trajectory accuracy: time association, Horn/Umeyama alignment, ATE and RPE.

The project's own implementation (evo is GPL-3 and only cross-checks it in tests). Semantics follow
evo and the TUM RGB-D tools the paper used:

* association: each pose of the shorter trajectory is matched to the nearest stamp of the other
  within ``max_dt`` (ties go to the earlier stamp), one-to-one;
* alignment: Umeyama's closed form on matched positions, moving the estimate onto the ground
  truth: ``p' = s R p + t``, ``R_pose' = R R_pose`` (``s = 1`` unless ``sim3``);
* ATE: RMSE of ``|p_gt - p_est'|`` over matched poses, m;
* RPE: for pose pairs (i, j) separated by ``delta``, ``E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)``;
  RMSE of ``|t(E)|`` (m) and of the rotation angle of ``E`` (deg), on the aligned estimate.

All poses are ``T_world_body`` (4x4); stamps are seconds.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from hybrid_tio.core.conventions import inv_T
from hybrid_tio.core.trajectory import Trajectory

AlignMode = Literal["se3", "sim3", "none"]
DeltaUnit = Literal["frames", "m", "s"]
ALIGN_MODES: tuple[str, ...] = ("se3", "sim3", "none")
DELTA_UNITS: tuple[str, ...] = ("frames", "m", "s")

DEGENERATE_RATIO = 1e-6
"""Alignment is refused when the second singular value of the position cross-covariance is below
this fraction of the first (points on a line: the rotation about it is undetermined)."""
DEGENERATE_VARIANCE_M2 = 1e-12
"""... or when the first is below this (m^2): a static trajectory (evo #240, #633, #659)."""


class MetricsError(ValueError):
    """The metric cannot be computed (no association, too few poses, degenerate alignment)."""


class DegenerateAlignmentError(MetricsError):
    """Umeyama alignment is not unique: the matched positions are static or collinear."""


@dataclass(frozen=True)
class Alignment:
    """Similarity ``p -> s R p + t`` applied to the estimate."""

    R: np.ndarray
    t: np.ndarray
    s: float = 1.0

    def apply(self, poses: np.ndarray) -> np.ndarray:
        """Transform (N, 4, 4) poses: positions ``s R p + t``, orientations ``R R_pose``."""
        out = np.array(poses, dtype=np.float64, copy=True)
        out[:, :3, :3] = self.R @ out[:, :3, :3]
        out[:, :3, 3] = self.s * out[:, :3, 3] @ self.R.T + self.t
        return out


IDENTITY = Alignment(np.eye(3), np.zeros(3), 1.0)


def associate(gt: Trajectory, est: Trajectory, max_dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(i_gt, i_est)`` of matched poses, nearest stamp within ``max_dt`` seconds.

    Each pose of the trajectory with fewer poses (the estimate on a tie) looks up its nearest stamp in
    the other; ties go to the earlier stamp. A pose claimed twice keeps only its closest partner, so
    the matching is one-to-one. Raises ``MetricsError`` when nothing matches.
    """
    if max_dt < 0:
        raise ValueError("max_dt must be >= 0")
    short_is_gt = len(est) > len(gt)
    ts, tl = (gt.stamps_s, est.stamps_s) if short_is_gt else (est.stamps_s, gt.stamps_s)
    lb = np.searchsorted(tl, ts, side="right") - 1  # last long stamp <= ts (-1: none)
    ub = lb + 1  # first long stamp > ts (len: none)
    d_lb = np.where(lb >= 0, ts - tl[np.clip(lb, 0, None)], np.inf)
    d_ub = np.where(ub < len(tl), tl[np.clip(ub, None, len(tl) - 1)] - ts, np.inf)
    take_ub = (d_ub < d_lb) & (d_ub <= max_dt)
    take_lb = ~take_ub & (d_lb <= max_dt)
    i_short = np.flatnonzero(take_ub | take_lb)
    i_long = np.where(take_ub, ub, lb)[i_short]
    dt = np.abs(tl[i_long] - ts[i_short])
    # one-to-one: among short poses claiming the same long pose keep the closest (first on ties)
    order = np.lexsort((i_short, dt, i_long))
    _, first = np.unique(i_long[order], return_index=True)
    keep = np.sort(order[first])
    i_short, i_long = i_short[keep], i_long[keep]
    if len(i_short) == 0:
        raise MetricsError(f"no pose of the estimate is within max_dt={max_dt} s of a ground-truth pose")
    return (i_short, i_long) if short_is_gt else (i_long, i_short)


def umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool) -> Alignment:
    """Least-squares similarity mapping points ``src`` (N, 3) onto ``dst`` (N, 3) (Umeyama 1991).

    Raises ``DegenerateAlignmentError`` for static or collinear point sets.
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3:
        raise ValueError("umeyama needs two (N, 3) arrays of equal shape")
    n = len(src)
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    xs, xd = src - mu_s, dst - mu_d
    var_s = float(np.sum(xs**2)) / n
    cov = xd.T @ xs / n
    U, d, Vt = np.linalg.svd(cov)
    if d[0] <= DEGENERATE_VARIANCE_M2 or d[1] <= DEGENERATE_RATIO * d[0]:
        kind = "static" if d[0] <= DEGENERATE_VARIANCE_M2 else "collinear (straight line)"
        raise DegenerateAlignmentError(
            f"Umeyama alignment is degenerate: the {n} matched positions are {kind}, so the alignment "
            "is not unique (evo #633); evaluate a longer, non-straight segment or use --align none")
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1.0
    R = U @ S @ Vt
    s = float(np.trace(np.diag(d) @ S) / var_s) if with_scale else 1.0
    return Alignment(R, mu_d - s * R @ mu_s, s)


def align(gt_poses: np.ndarray, est_poses: np.ndarray, mode: AlignMode) -> Alignment:
    """Alignment of matched estimate poses onto matched ground-truth poses (both (N, 4, 4))."""
    if mode not in ALIGN_MODES:
        raise ValueError(f"align must be one of {ALIGN_MODES}, got {mode!r}")
    if mode == "none":
        return IDENTITY
    return umeyama(est_poses[:, :3, 3], gt_poses[:, :3, 3], with_scale=(mode == "sim3"))


_align = align  # evaluate_result's parameter ``align`` shadows the function


def ate(gt_poses: np.ndarray, est_poses: np.ndarray) -> np.ndarray:
    """Per-pose absolute translation errors (m) of already aligned, matched poses."""
    return np.linalg.norm(gt_poses[:, :3, 3] - est_poses[:, :3, 3], axis=1)


def rpe_pairs(poses: np.ndarray, stamps_s: np.ndarray, delta: float, unit: DeltaUnit, *,
              all_pairs: bool = True, rel_tol: float = 0.1) -> np.ndarray:
    """Index pairs (M, 2) with ``i < j`` separated by ``delta`` along ``poses``/``stamps_s``.

    ``frames``: ``j = i + delta``. ``m``: travelled path length between i and j. ``s``: elapsed time.
    ``all_pairs`` starts a pair at every pose (TUM tools); otherwise pairs are consecutive and
    non-overlapping (evo's default). With all pairs, ``m`` and ``s`` take the ``j`` whose separation is
    closest to ``delta`` and keep the pair only within ``rel_tol * delta`` of it (evo's rule).
    """
    if unit not in DELTA_UNITS:
        raise ValueError(f"delta unit must be one of {DELTA_UNITS}, got {unit!r}")
    if delta <= 0:
        raise ValueError("delta must be > 0")
    n = len(poses)
    if unit == "frames":
        if float(delta) != int(delta):
            raise ValueError("a delta in frames must be an integer")
        k = int(delta)
        starts = np.arange(0, n - k) if all_pairs else np.arange(0, n - k, k)
        return np.stack([starts, starts + k], axis=1).astype(int).reshape(-1, 2)
    if unit == "m":
        steps = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
        along = np.concatenate([[0.0], np.cumsum(steps)])
    else:
        along = np.asarray(stamps_s, dtype=np.float64) - float(stamps_s[0])
    if all_pairs:
        return _pairs_nearest_ahead(along, float(delta), rel_tol * float(delta))
    ids, acc = [0], 0.0
    for i in range(1, n):
        acc += along[i] - along[i - 1]
        if acc >= delta:
            ids.append(i)
            acc = 0.0
    return np.stack([ids[:-1], ids[1:]], axis=1).astype(int).reshape(-1, 2)


def _pairs_nearest_ahead(along: np.ndarray, delta: float, tol: float) -> np.ndarray:
    """For every i, the first j > i whose ``along[j] - along[i]`` is closest to ``delta`` (non-decreasing
    ``along``), kept when within ``tol``. Vectorised equivalent of evo's per-pose argmin."""
    n = len(along)
    i = np.arange(n - 1)
    target = along[:-1] + delta
    hi = np.searchsorted(along, target, side="left")  # first index at or past the target (> i since delta > 0)
    lo = hi - 1
    d_hi = np.where(hi < n, along[np.minimum(hi, n - 1)] - target, np.inf)
    d_lo = np.where(lo > i, target - along[np.maximum(lo, 0)], np.inf)
    use_lo = d_lo <= d_hi  # a tie goes to the earlier pose
    j = np.where(use_lo, lo, np.minimum(hi, n - 1))
    j = np.maximum(np.searchsorted(along, along[j], side="left"), i + 1)  # first pose of a plateau
    keep = np.where(use_lo, d_lo, d_hi) <= tol
    return np.stack([i[keep], j[keep]], axis=1).astype(int).reshape(-1, 2)


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """Rotation angles (rad) of a stack (..., 3, 3), accurate near 0 and pi (atan2 of sin and cos)."""
    v = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    return np.arctan2(0.5 * np.linalg.norm(v, axis=-1), 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0))


def rpe(gt_poses: np.ndarray, est_poses: np.ndarray, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Relative pose errors over ``pairs``: (translation norms m, rotation angles deg)."""
    pairs = np.asarray(pairs, dtype=int).reshape(-1, 2)
    i, j = pairs[:, 0], pairs[:, 1]
    Q = inv_T(gt_poses[i]) @ gt_poses[j]
    P = inv_T(est_poses[i]) @ est_poses[j]
    E = inv_T(Q) @ P
    trans = np.linalg.norm(E[:, :3, 3], axis=1)
    return trans, np.degrees(rotation_angle(E[:, :3, :3]))


def rmse(x: np.ndarray) -> float:
    """Root mean square of ``x`` (nan for an empty array)."""
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else float("nan")


@dataclass
class EvalResult:
    """Numbers and the arrays behind them. ``summary()`` is what ``hybrid-tio eval --json`` prints.

    Attributes:
        stamps_s: (N,) ground-truth stamps of the matched poses, s.
        gt_poses, est_poses: (N, 4, 4) matched poses; ``est_poses`` after alignment.
        alignment: the similarity applied to the estimate.
        ate_errors_m: (N,) absolute translation errors, m.
        rpe_pairs: (M, 2) indices into the matched arrays.
        rpe_trans_errors_m, rpe_rot_errors_deg: (M,) relative errors per pair, m and deg.
        settings: align mode, max_dt (s), delta and its unit, all_pairs.
    """

    stamps_s: np.ndarray
    gt_poses: np.ndarray
    est_poses: np.ndarray
    alignment: Alignment
    ate_errors_m: np.ndarray
    rpe_pairs: np.ndarray
    rpe_trans_errors_m: np.ndarray
    rpe_rot_errors_deg: np.ndarray
    settings: dict

    @property
    def n_matched(self) -> int:
        return len(self.stamps_s)

    def summary(self) -> dict:
        """``{ate_rmse_m, rpe_trans_m, rpe_rot_deg, scale, n_matched, path_length_m}``.

        RPE entries are RMSEs over the pairs (nan when no pair fits); ``path_length_m`` is the path
        length of the matched ground truth; ``scale`` is the sim3 factor (1 otherwise).
        """
        steps = np.linalg.norm(np.diff(self.gt_poses[:, :3, 3], axis=0), axis=1)
        return {
            "ate_rmse_m": rmse(self.ate_errors_m),
            "rpe_trans_m": rmse(self.rpe_trans_errors_m),
            "rpe_rot_deg": rmse(self.rpe_rot_errors_deg),
            "scale": float(self.alignment.s),
            "n_matched": int(self.n_matched),
            "path_length_m": float(steps.sum()),
        }


def evaluate_result(gt: Trajectory, est: Trajectory, *, align: AlignMode = "se3", max_dt: float = 0.02,
                    delta: float = 1.0, delta_unit: DeltaUnit = "s", all_pairs: bool = True,
                    rel_tol: float = 0.1) -> EvalResult:
    """Associate, align (``se3``/``sim3``/``none``), then ATE and RPE. RPE pairs are chosen on the
    matched ground truth (path length for ``m``, GT stamps for ``s``). Defaults: the TUM tools'
    RPE over 1 s with all pairs; ``max_dt`` in s."""
    i_gt, i_est = associate(gt, est, max_dt)
    gtp, estp = gt.poses[i_gt], est.poses[i_est]
    n_min = 1 if align == "none" else 3
    if len(i_gt) < n_min:
        raise MetricsError(f"only {len(i_gt)} matched pose(s); {align} alignment needs at least {n_min}")
    A = _align(gtp, estp, align)
    est_al = A.apply(estp)
    pairs = rpe_pairs(gtp, gt.stamps_s[i_gt], delta, delta_unit, all_pairs=all_pairs, rel_tol=rel_tol)
    tr, rot = rpe(gtp, est_al, pairs)
    settings = {"align": align, "max_dt_s": max_dt, "delta": delta, "delta_unit": delta_unit, "all_pairs": all_pairs}
    return EvalResult(gt.stamps_s[i_gt], gtp, est_al, A, ate(gtp, est_al), pairs, tr, rot, settings)


def evaluate(gt: Trajectory, est: Trajectory, **kwargs) -> dict:
    """``evaluate_result(gt, est, **kwargs).summary()``: the dict ``hybrid-tio eval --json`` prints."""
    return evaluate_result(gt, est, **kwargs).summary()
