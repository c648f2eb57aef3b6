"""Re-initialising the window: after a long IMU gap cut the chain, or after a smoother failure.

Priors after a failure are the last marginals of the newest key, inflated (``reinit_inflation``);
without marginals, and after a cut, fixed fallback sigmas (``PriorConfig.reinit_*``, ``cut_vel_sigma_mps``).
"""
from __future__ import annotations

import numpy as np

from hybrid_tio.core.conventions import ns_to_s
from hybrid_tio.core.errors import EstimationError
from hybrid_tio.core.events import EventType, RunEvent, event
from hybrid_tio.factors.graph_config import PriorConfig
from hybrid_tio.factors.smoother import KeyframeSmoother, KeyState

Covariances = tuple[np.ndarray, np.ndarray, np.ndarray]
"""Prior covariances (pose 6x6 GTSAM order, velocity 3x3, bias 6x6 accel then gyro)."""


def fallback_priors(cfg: PriorConfig, vel_sigma_mps: float, extra_pos_m: float = 0.0) -> Covariances:
    """Fixed re-initialisation priors; the position sigma grows by ``extra_pos_m``."""
    pose = np.diag([cfg.reinit_rot_sigma_rad**2] * 3 + [(cfg.reinit_pos_sigma_m + extra_pos_m) ** 2] * 3)
    return pose, np.eye(3) * vel_sigma_mps**2, np.diag([cfg.accel_bias_sigma**2] * 3 + [cfg.gyro_bias_sigma**2] * 3)


def cut_priors(cfg: PriorConfig, coast_s: float) -> Covariances:
    """Priors after a cut: the velocity is unknown across the gap, so the position grows with its length."""
    return fallback_priors(cfg, cfg.cut_vel_sigma_mps, cfg.cut_vel_sigma_mps * coast_s)


def failure_priors(sm: KeyframeSmoother, k_prev: int, cfg: PriorConfig) -> Covariances:
    """Priors after a smoother failure: the inflated last marginals of key ``k_prev`` when GTSAM gives them."""
    marg = sm.last_marginals(k_prev)
    if marg is None:
        return fallback_priors(cfg, cfg.reinit_vel_sigma_mps)
    inflation = cfg.reinit_inflation**2
    return tuple(c * inflation for c in marg)


def restart(sm: KeyframeSmoother, k: int, guess: KeyState, covs: Covariances) -> None:
    """Re-initialise the window at key ``k`` with priors ``covs``. A prior-only graph with positive-definite
    covariances does not fail; if it does, the run cannot go on: ``EstimationError``."""
    err = sm.start(k, guess, *covs)
    if err:
        raise EstimationError(f"graph mode: re-initialisation failed at t={ns_to_s(guess.t_ns):.3f} s: {err}")


def recover(sm: KeyframeSmoother, k_prev: int, k: int, guess: KeyState, err: str, cfg: PriorConfig) -> RunEvent:
    """Restart at key ``k`` from ``guess`` after the smoother failed with ``err``; returns the event."""
    covs = failure_priors(sm, k_prev, cfg)
    restart(sm, k, guess, covs)
    return event(EventType.RECOVERY, ns_to_s(guess.t_ns), message=err)
