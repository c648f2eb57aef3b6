"""The foot IMU in the graph (hand-held): one foot point ``F(j)`` (world, m) per stance of the foot ZUPT-INS.

The foot ZUPT-INS (``factors.zupt_ins`` with the stance detector of ``factors.zv_detectors``, ``ZuptConfig``
defaults) runs once over the foot IMU; its stances are moved onto the camera clock by the body IMU's offset (the
two IMUs share a clock). At each stance midpoint it gives the foot position in its own frame (yaw 0 at its start).
When a keyframe follows a stance, ``F(j)`` enters the graph with

- the separation factors to that keyframe's body pose (``foot_factors``: a Gaussian anchor and the bound), and
- a displacement factor from the previous foot point (``foot_factors.displacement_factor``): the ZUPT-INS
  displacement rotated into the world by the heading ``H(j)`` (``Rot2``) of the ZUPT-INS frame, a state of the
  graph chained by a random walk (``heading_rate_sigma_rad_s``). The body gives the heading, the foot distance and
  height. A chain starts from the least-squares angle between recent foot and body displacements, used only as
  the heading's first guess: fed in as a measurement, the body's own heading came back as evidence and the body
  drifted with the lagging guess (validation walk hh_library_5, oracle measurements: yaw error 8.5 deg after 114 s
  against a marginal sigma of 0.6 deg).

Four variants, measured with the shipped network (their code was not committed), were not kept; the first three
on 2026-12-16:

- a heading-free stride (its horizontal length and height change only, the body alone giving heading): graph ATE
  0.280 / 0.307 / 0.494 m against 0.132 / 0.242 / 0.363 m on hh_corridor_4 / hh_library_5 (validation) /
  hh_library_4 (train), so the foot's heading carries information;
- a pedestrian walking-direction prior (stride direction against the mean body yaw, sigma 18.1 deg from the truth
  of the 736 train/validation strides, Huber): ATE +7 / +3 / -3 / -1 / +6 % on hh_library_3 / hh_library_4 /
  hh_office_1 / hh_office_2 / hh_corridor_3 (train), too weak to help;
- the separation at the stance time (the keyframe's position moved back by its velocity ``V(k)`` times the 0 to
  67 ms from the stance midpoint): geometric-mean ATE +4 % over the first 8 train walks (-12 % to +27 % per walk).
- the anchor in the body's heading frame (along and across the body x axis projected on the horizontal), refitted
  at the stances the ZUPT-INS detects with the body at the next thermal frame (paper-plus's 757 hand-held train and
  validation stances: mean offset -0.026 m along / -0.090 m across, spread 0.088 / 0.027 / 0.017 m along / across /
  vertically, largest distance from the centre 0.366 m; the true stance midpoints spread 0.052 m along), sigmas
  0.09 / 0.03 / 0.02 m and ``r_max_m`` 0.4 (2026-12-25): over the ten hand-held train and validation walks of
  paper-plus (default sensors, the shipped model) a geometric-mean ATE ratio of 0.989, worst walk +24 %
  (hh_corridor_3 0.070 -> 0.087 m), against a rule set before the runs (<= 0.97, no walk above +15 %).

Implements :class:`~hybrid_tio.factors.graph.step.FactorSource`.
"""
from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import gtsam
import numpy as np

from hybrid_tio.core.conventions import ns_to_s
from hybrid_tio.core.errors import DataError
from hybrid_tio.core.events import EventType, RunEvent, event
from hybrid_tio.core.sensors import ImuSensor
from hybrid_tio.core.sequence import ImuData
from hybrid_tio.factors.baseline_config import ZuptConfig
from hybrid_tio.factors.foot_factors import anchor_factor, bound_factor, displacement_factor, separation
from hybrid_tio.factors.graph.foot_config import FootFactorConfig
from hybrid_tio.factors.graph.step import KeyframeStep
from hybrid_tio.factors.smoother import VariableKind, X
from hybrid_tio.factors.strapdown import static_init
from hybrid_tio.factors.zupt_ins import run_filter
from hybrid_tio.factors.zv_detectors import detect, resolve_sigmas, runs

F = gtsam.symbol_shorthand.F
"""Foot point keys, one per stance."""
H = gtsam.symbol_shorthand.H
"""Heading keys of the ZUPT-INS frame (``Rot2``, world from that frame), one per foot point with a displacement."""


@dataclass(frozen=True)
class FootStances:
    """The foot ZUPT-INS at the midpoint of each detected stance after its static start."""

    t_ns: np.ndarray
    """(n,) stamps on the clock of the foot IMU it ran on, ns."""
    p: np.ndarray
    """(n, 3) positions in the ZUPT-INS frame (yaw 0 at its start), m."""
    sigma: np.ndarray
    """(n, 3) position sigmas, m."""

    @classmethod
    def none(cls) -> FootStances:
        """No stances (a walk without a stance after the static start, or a ZUPT-INS that could not start)."""
        return cls(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)))

    def shifted(self, offset_ns: int) -> FootStances:
        """The same stances with stamps - ``offset_ns`` (the filter depends on sample spacing only)."""
        return FootStances(self.t_ns - offset_ns, self.p, self.sigma)


def stance_records(imu: ImuData, sensor: ImuSensor, where: str) -> dict[str, np.ndarray] | None:
    """Run the foot ZUPT-INS over ``imu`` and return its record at the stance midpoints (``zupt_ins.run_filter``'s
    ``t_ns``, ``R``, ``p``, ``v``, ``sigma``), None without a stance (``where`` names the IMU in a ``DataError``
    when the filter cannot start)."""
    cfg = ZuptConfig()
    init = static_init(imu, sensor, cfg.init, where)
    sa, sg = resolve_sigmas(cfg.detector, sensor.accel_noise_density, sensor.gyro_noise_density, sensor.rate_hz)
    _, zv = detect(imu.accel, imu.gyro, sensor.rate_hz, sa, sg, cfg.detector)
    starts, ends = runs(zv)
    keep = starts > init.index
    mids = (imu.stamps_ns[starts[keep]] + imu.stamps_ns[ends[keep] - 1]) // 2
    if len(mids) == 0:
        return None
    return run_filter(imu, sensor, zv, init, mids.astype(np.int64), cfg.ekf)


def stance_positions(imu: ImuData, sensor: ImuSensor, where: str) -> FootStances:
    """The stances of :func:`stance_records` as :class:`FootStances`."""
    res = stance_records(imu, sensor, where)
    if res is None:
        return FootStances.none()
    return FootStances(res["t_ns"], res["p"], res["sigma"][:, :3])


def heading(pairs: list[tuple[np.ndarray, np.ndarray]]) -> float:
    """Least-squares angle (rad) rotating the foot displacements onto the body displacements (horizontal):
    ``atan2(sum f x b, sum f . b)`` over the (foot, body) pairs."""
    cross = sum(f[0] * b[1] - f[1] * b[0] for f, b in pairs)
    dot = sum(f[0] * b[0] + f[1] * b[1] for f, b in pairs)
    return float(np.arctan2(cross, dot))


def displacement_covariance(d: np.ndarray, var_growth: np.ndarray, psi: float, cfg: FootFactorConfig) -> np.ndarray:
    """World covariance (m^2) of a ZUPT-frame displacement ``d`` (m) under the heading ``psi`` (rad): the filter's
    sigma growth, a fraction of the length and a floor per axis of that frame, rotated by ``psi`` about z."""
    c, s = np.cos(psi), np.sin(psi)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    per_axis = (np.maximum(var_growth, 0.0) + (cfg.displacement_sigma_fraction * float(np.linalg.norm(d))) ** 2
                + cfg.displacement_floor_m**2)
    return Rz @ np.diag(per_axis) @ Rz.T


class FootSource:
    """Foot points at the stances of the foot ZUPT-INS, with separation and displacement factors.

    ``fused`` counts the foot points added, ``chained`` the displacement factors. A foot IMU the ZUPT-INS cannot
    start on (no still window at its start) adds nothing; the first step reports it as a ``warning`` event."""

    variables: ClassVar[dict[str, tuple[VariableKind, int]]] = {"f": ("position", 3), "h": ("rotation", 1)}
    """The symbol characters of ``F`` and ``H`` (``step.FactorSource``)."""

    def __init__(self, stances: Callable[[], FootStances], cfg: FootFactorConfig):
        """``stances()`` gives the stances on the camera clock (:func:`stance_positions`; it may be the result of
        a run in another thread), or raises the ``DataError`` of a foot IMU the ZUPT-INS cannot start on."""
        self.cfg = cfg
        self.pending: list[RunEvent] = []
        try:
            st = stances()
        except DataError as exc:
            st = FootStances.none()
            self.pending.append(event(EventType.WARNING, None, message=f"foot IMU not fused: {exc}"))
        self.t_ns, self.p, self.sigma = st.t_ns, st.p, st.sigma
        self.offset_xy = np.array([cfg.offset_x_m, cfg.offset_y_m])
        self.anchor_sigmas = np.array([cfg.anchor_sigma_xy_m, cfg.anchor_sigma_xy_m, cfg.anchor_sigma_z_m])
        self.next = 0
        self.last: tuple[int, int, np.ndarray] | None = None
        """(stance index, body key, body position) of the newest foot point in the graph."""
        self.last_heading: tuple[int, int] | None = None
        """(stance index, body key) of the newest heading state ``H`` in the chain."""
        self.strides: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=cfg.heading_strides)
        self.fused = 0
        """Foot points added to the graph."""
        self.chained = 0
        """Displacement factors added."""

    def add_to(self, step: KeyframeStep, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> list[RunEvent]:
        """Add the foot points of the stances since the previous keyframe, tied to key ``step.k``."""
        events, self.pending = self.pending, []
        while self.next < len(self.t_ns) and self.t_ns[self.next] <= step.t_ns:
            j = self.next
            self.next += 1
            if self.t_ns[j] < step.prev.t_ns:
                continue  # its keyframe interval was skipped (an IMU cut): no body key to tie it to
            self._add_foot(j, step, graph, values)
        return events

    def _add_foot(self, j: int, step: KeyframeStep, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> None:
        """Foot point ``F(j)`` at its anchor centre, its separation factors to ``X(step.k)``, and the displacement
        from the previous foot point when that one is still in the window (see the module doc)."""
        cfg, body = self.cfg, step.guess.pose
        values.insert(F(j), -separation(body, np.zeros(3), self.offset_xy, cfg.height_m)[0])  # the anchor centre
        graph.add(anchor_factor(X(step.k), F(j), self.offset_xy, cfg.height_m, self.anchor_sigmas))
        graph.add(bound_factor(X(step.k), F(j), self.offset_xy, cfg.height_m, cfg.r_max_m, cfg.bound_sigma_m))
        self.fused += 1
        if self.last is not None and step.smoother.in_window(self.last[1], step.t_ns):
            i, _, body_i = self.last
            d = self.p[j] - self.p[i]
            long_stride = np.linalg.norm(d[:2]) > cfg.min_stride_m
            if long_stride:
                self.strides.append((d[:2], body[:2, 3] - body_i[:2]))
            prev = self.last_heading
            if prev is not None and not step.smoother.in_window(prev[1], step.t_ns):
                prev = None
            if prev is not None or (long_stride and len(self.strides) >= cfg.min_strides):
                self._chain(i, j, d, prev, step, graph, values)
        else:
            self.strides.clear()  # the chain starts again (first stance, or the window restarted)
            self.last_heading = None
        self.last = (j, step.k, body[:3, 3].copy())

    def _chain(self, i: int, j: int, d: np.ndarray, prev: tuple[int, int] | None, step: KeyframeStep,
               graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> None:
        """Heading state ``H(j)`` (first guess: the recent strides' angle), the displacement factor ``F(i) -> F(j)``
        under it, and its random walk from the previous heading state ``prev`` (none at a chain's start)."""
        cfg = self.cfg
        psi = heading(list(self.strides)) if self.strides else 0.0
        values.insert(H(j), gtsam.Rot2(psi))
        cov = displacement_covariance(d, self.sigma[j] ** 2 - self.sigma[i] ** 2, psi, cfg)
        graph.add(displacement_factor(F(i), F(j), H(j), d, cov, cfg.displacement_huber_k))
        if prev is not None:
            dt_s = ns_to_s(int(self.t_ns[j] - self.t_ns[prev[0]]))
            sigma = max(cfg.heading_rate_sigma_rad_s * dt_s, 1e-6)
            graph.add(gtsam.BetweenFactorRot2(H(prev[0]), H(j), gtsam.Rot2(0.0),
                                              gtsam.noiseModel.Isotropic.Sigma(1, sigma)))
        self.last_heading = (j, step.k)
        self.chained += 1
