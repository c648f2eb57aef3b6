"""Sliding-window smoother over keyframe states X (Pose3, T_world_body), V (world velocity, m s^-1)
and B (IMU bias, accel then gyro), on GTSAM's ``IncrementalFixedLagSmoother``.

Rules that keep GTSAM's fixed-lag marginalisation out of trouble: every key gets a timestamp, every
new state arrives with its IMU factor, and a factor may reference only keys that are still well
inside the window (``in_window``). A key's output is its smoothed estimate and marginals once it is
``output_delay_s`` old (at most the lag): marginals of older keys, deeper in the Bayes tree, cost
more. With ``marginalize_every_s`` keys leave, and are reported, a bucket of time at once (GTSAM then
re-eliminates the tree and computes its shortcut once per bucket, not once per key). ``update`` never
raises: on any GTSAM exception it returns the message, and the caller re-initialises from the last good
estimate (``start``) and records the event.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import gtsam
import numpy as np

from hybrid_tio.core.conventions import NS_PER_S
from hybrid_tio.factors.graph_config import SmootherConfig

X = gtsam.symbol_shorthand.X
V = gtsam.symbol_shorthand.V
B = gtsam.symbol_shorthand.B


@dataclass
class KeyState:
    """One keyframe's estimate. ``pose`` is T_world_body (4x4); covariances are None until known."""

    t_ns: int
    pose: np.ndarray
    vel: np.ndarray
    bias: gtsam.imuBias.ConstantBias
    pose_cov: np.ndarray | None = None
    """6x6 marginal, GTSAM order [rot, trans], tangent at ``pose``."""
    vel_cov: np.ndarray | None = None
    """3x3 marginal of the world velocity, (m s^-1)^2."""

    @property
    def nav(self) -> gtsam.NavState:
        """The state as a GTSAM ``NavState``."""
        return gtsam.NavState(gtsam.Pose3(self.pose), self.vel)


def prior_factors(k: int, state: KeyState, pose_cov: np.ndarray, vel_cov: np.ndarray,
                  bias_cov: np.ndarray) -> gtsam.NonlinearFactorGraph:
    """Priors on X(k), V(k), B(k) at ``state`` with the given covariances (GTSAM orders)."""
    g = gtsam.NonlinearFactorGraph()
    g.add(gtsam.PriorFactorPose3(X(k), gtsam.Pose3(state.pose), gtsam.noiseModel.Gaussian.Covariance(pose_cov)))
    g.add(gtsam.PriorFactorVector(V(k), state.vel, gtsam.noiseModel.Gaussian.Covariance(vel_cov)))
    g.add(gtsam.PriorFactorConstantBias(B(k), state.bias, gtsam.noiseModel.Gaussian.Covariance(bias_cov)))
    return g


def state_values(k: int, state: KeyState) -> gtsam.Values:
    """Initial values of X(k), V(k), B(k)."""
    v = gtsam.Values()
    v.insert(X(k), gtsam.Pose3(state.pose))
    v.insert(V(k), state.vel)
    v.insert(B(k), state.bias)
    return v


VariableKind = Literal["pose", "position", "rotation", "velocity", "bias"]
"""What a variable's tangent holds, for its relinearisation threshold (``SmootherConfig``): a Pose3 ([rotation,
translation]), a position (m), a rotation (rad), a velocity (m s^-1) or an IMU bias."""
STATE_VARIABLES: dict[str, tuple[VariableKind, int]] = {"x": ("pose", 6), "v": ("velocity", 3), "b": ("bias", 6)}
"""The keyframe states' symbol characters, with their kind and tangent dimension."""


def relinearize_thresholds(cfg: SmootherConfig, variables: Mapping[str, tuple[VariableKind, int]]) -> float | dict:
    """ISAM2's relinearisation threshold: one number when every kind has the same, else per symbol character
    (ISAM2 then needs an entry for every character in the graph) a vector over the tangent."""
    rot, pos, vel = (cfg.relinearize_threshold, cfg.relinearize_position_threshold_m,
                     cfg.relinearize_velocity_threshold_mps)
    if rot == pos == vel:
        return rot
    per_kind = {"position": pos, "rotation": rot, "velocity": vel, "bias": rot}
    return {ch: np.array([rot] * 3 + [pos] * 3 if kind == "pose" else [per_kind[kind]] * dim, dtype=np.float64)
            for ch, (kind, dim) in variables.items()}


class KeyframeSmoother:
    """Fixed-lag smoother over keyframes indexed 0, 1, 2, ... with timestamps in ns. ``variables`` names the
    symbol characters the factor sources add beyond X, V and B (kind and tangent dimension)."""

    def __init__(self, cfg: SmootherConfig, variables: Mapping[str, tuple[VariableKind, int]] | None = None):
        self.cfg = cfg
        self._thresholds = relinearize_thresholds(cfg, {**STATE_VARIABLES, **(variables or {})})
        self.finished: dict[int, KeyState] = {}
        """Reported keys with their output estimates and marginals."""
        self.current: dict[int, KeyState] = {}
        """Keys in the window, with their estimate from the update that added them."""
        self.marginal_failures = 0
        self._bucket_ns = int(round(cfg.marginalize_every_s * NS_PER_S))
        """Length of a marginalisation bucket, ns (0: no batches)."""
        self._buckets_kept = -(-int(round(cfg.lag_s * NS_PER_S)) // self._bucket_ns) if self._bucket_ns else 0
        """With batches: how many whole buckets before the newest one's stay in the window (>= ``lag_s``)."""
        self._new_smoother()

    def _new_smoother(self) -> None:
        p = gtsam.ISAM2Params()
        if isinstance(self._thresholds, dict):
            per_char = gtsam.ISAM2ThresholdMap()
            for ch, vec in self._thresholds.items():
                per_char.insert((ch, vec))
            p.setRelinearizeThreshold(per_char)
        else:
            p.setRelinearizeThreshold(self._thresholds)
        p.relinearizeSkip = self.cfg.relinearize_skip
        p.enablePartialRelinearizationCheck = self.cfg.relinearize_partial_check
        p.setFactorization(self.cfg.factorization)
        self.smoother = gtsam.IncrementalFixedLagSmoother(self._gtsam_lag_s(), p)

    # ---------------------------------------------------------------------------- time buckets
    def _gtsam_lag_s(self) -> float:
        """The lag GTSAM applies to the stamps of ``_stamp_s``: with batches, half a bucket past the last bucket
        kept, so that float rounding never decides whether a bucket leaves."""
        if not self._bucket_ns:
            return self.cfg.lag_s
        return (self._buckets_kept + 0.5) * self._bucket_ns / NS_PER_S

    def _stamp_s(self, t_ns: int) -> float:
        """The timestamp GTSAM gets for a key at ``t_ns``: its own, or with batches the start of its bucket."""
        b = self._bucket_ns
        return (t_ns if not b else (t_ns // b) * b) / NS_PER_S

    def _new_bucket(self, t_new_ns: int) -> bool:
        """True when a key at ``t_new_ns`` starts a new bucket (always without batches): only then are keys
        reported, all at once, so that GTSAM computes the Bayes tree's shortcut for their marginals once."""
        b = self._bucket_ns
        return not b or not self.current or t_new_ns // b != self.latest()[1].t_ns // b

    def _leaves(self, t_key_ns: int, t_new_ns: int) -> bool:
        """True when GTSAM marginalises a key at ``t_key_ns`` in the update that adds a key at ``t_new_ns``
        (its rule: stamp < newest stamp - lag; 1 ms to spare for float rounding without batches)."""
        b = self._bucket_ns
        if not b:
            return (t_new_ns - t_key_ns) / NS_PER_S > self.cfg.lag_s - 1e-3
        return t_new_ns // b - t_key_ns // b > self._buckets_kept

    # ---------------------------------------------------------------------------- window
    def in_window(self, k: int, t_new_ns: int) -> bool:
        """True when key ``k`` may be referenced by a factor added together with a key at ``t_new_ns``."""
        s = self.current.get(k)
        return s is not None and (t_new_ns - s.t_ns) / NS_PER_S < self.cfg.lag_s - self.cfg.lag_margin_s

    def latest(self) -> tuple[int, KeyState]:
        """The newest key in the window and its estimate."""
        k = max(self.current)
        return k, self.current[k]

    def _report(self, keys: list[int]) -> None:
        """Record the smoothed estimates and marginals of ``keys`` as their output. Where GTSAM cannot
        give them (after a failure) the cached estimate is kept and the marginals are NaN."""
        for k in keys:
            c = self.current[k]
            s = KeyState(c.t_ns, c.pose, c.vel, c.bias)
            try:
                s.pose = self.smoother.calculateEstimatePose3(X(k)).matrix()
                s.vel = np.asarray(self.smoother.calculateEstimateVector(V(k)))
                s.bias = self.smoother.calculateEstimateConstantBias(B(k))
                s.pose_cov = self.smoother.marginalCovariance(X(k))
                s.vel_cov = self.smoother.marginalCovariance(V(k))
            except Exception:  # GTSAM raises RuntimeError subclasses; any failure is recorded
                s.pose_cov, s.vel_cov = np.full((6, 6), np.nan), np.full((3, 3), np.nan)
                self.marginal_failures += 1
            self.finished[k] = s

    def _drop(self, keys: list[int]) -> None:
        """Remove ``keys`` from the window, reporting those not reported yet."""
        self._report([k for k in keys if k not in self.finished])
        for k in keys:
            del self.current[k]

    # ---------------------------------------------------------------------------- updates
    def start(self, k: int, state: KeyState, pose_cov: np.ndarray, vel_cov: np.ndarray,
              bias_cov: np.ndarray) -> str | None:
        """(Re)start the window at key ``k`` with priors. Returns an error message on failure, else None."""
        self._drop(sorted(self.current))
        self._new_smoother()
        return self.update(k, state, prior_factors(k, state, pose_cov, vel_cov, bias_cov), state_values(k, state))

    def update(self, k: int, guess: KeyState, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
               remove: Sequence[int] = ()) -> str | None:
        """Add key ``k`` (values for X, V, B in ``values``, and any other new variables of the factor sources:
        every new variable is stamped with key ``k``'s time, so it leaves the window with it) with ``graph``,
        removing the factors at the slots ``remove`` (``new_factor_indices`` of earlier updates). Returns an error
        message on failure.

        Keys older than ``output_delay_s`` are reported first (estimate and marginals); keys that GTSAM
        marginalises in this update (``_leaves``: older than the lag, or in a bucket that is) leave the window."""
        if self._new_bucket(guess.t_ns):
            age = {j: (guess.t_ns - s.t_ns) / NS_PER_S for j, s in self.current.items()}
            due = sorted(j for j, a in age.items()
                         if a > min(self.cfg.output_delay_s, self.cfg.lag_s - 1e-3) and j not in self.finished)
            if due:
                self._report(due)
        leaving = []  # the window holds its keys oldest first, and a key leaves no later than any older one
        for j, s in self.current.items():
            if not self._leaves(s.t_ns, guess.t_ns):
                break
            leaving.append(j)
        if leaving:
            self._drop(leaving)
        try:
            # every new variable gets key k's stamp (_stamp_s); gtsam.Values itself is not iterable, hence keys()
            self._isam_update(graph, values, dict.fromkeys(values.keys(), self._stamp_s(guess.t_ns)), list(remove))
            est = KeyState(
                guess.t_ns,
                self.smoother.calculateEstimatePose3(X(k)).matrix(),
                np.asarray(self.smoother.calculateEstimateVector(V(k))),
                self.smoother.calculateEstimateConstantBias(B(k)),
            )
        except Exception as exc:  # any smoother exception must leave the run alive
            return f"{type(exc).__name__}: {exc}"
        self.current[k] = est
        return None

    def _isam_update(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, stamps: dict[int, float],
                     remove: list[int]) -> None:
        self.smoother.update(graph, values, stamps, remove)

    def new_factor_indices(self) -> list[int]:
        """Slots the last update gave its new factors, in their order in its graph."""
        return [int(i) for i in self.smoother.getISAM2Result().getNewFactorsIndices()]

    def last_marginals(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Pose, velocity and bias marginals of key ``k`` in the window, or None if GTSAM cannot give them."""
        try:
            return (self.smoother.marginalCovariance(X(k)), self.smoother.marginalCovariance(V(k)),
                    self.smoother.marginalCovariance(B(k)))
        except Exception:
            return None

    def joint_marginal(self, keys: list[int]) -> np.ndarray | None:
        """Joint marginal covariance of the GTSAM ``keys`` (in the window) in their given order, each
        block in its own tangent; None when GTSAM cannot give it."""
        try:
            jm = self.smoother.getISAM2().jointMarginalCovariance(gtsam.KeyVector(keys))
            return np.block([[jm.at(a, b) for b in keys] for a in keys])
        except Exception:
            return None

    def close(self) -> list[KeyState]:
        """Report every remaining key and return all outputs in key order."""
        self._drop(sorted(self.current))
        return [self.finished[k] for k in sorted(self.finished)]
