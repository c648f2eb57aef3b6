"""One keyframe step of the fusion and the interface through which measurement types add factors.

A new measurement type (wheel, foot, camera) is one class with ``add_to``; the fusion loop does not change.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import gtsam

from hybrid_tio.core.events import RunEvent
from hybrid_tio.factors.smoother import KeyframeSmoother, KeyState


@dataclass(frozen=True)
class KeyframeStep:
    """The new key ``k`` at ``t_ns`` (camera clock, ns), joined to the previous key ``k_prev`` by the IMU."""

    k: int
    """Index of the new key (X(k), V(k), B(k))."""
    t_ns: int
    """Stamp of the new key, ns."""
    k_prev: int
    """Index of the newest key already in the window."""
    prev: KeyState
    """Estimate of key ``k_prev``."""
    guess: KeyState
    """IMU prediction of the new key (its initial value)."""
    pim: gtsam.PreintegratedCombinedMeasurements
    """The IMU preintegrated from key ``k_prev`` to the new key (gives ``guess``)."""
    saturated: int
    """Clipped IMU samples in the interval (the IMU prediction is unreliable when > 0)."""
    window_start_ns: int
    """When the window was last (re)started, ns."""
    smoother: KeyframeSmoother
    """The window (read only: ``in_window``, ``current``)."""


class FactorSource(Protocol):
    """A measurement type: adds its factors for one keyframe step and says what it did. A source that adds variables
    of its own declares their symbol characters in a ``variables`` attribute, ``{char: (kind, dim)}``
    (``smoother.VariableKind``): the smoother's relinearisation thresholds need every character. A source whose
    factors need a tighter linearisation declares ``relinearize_caps``, ``{SmootherConfig field: upper bound}``."""

    def add_to(self, step: KeyframeStep, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> list[RunEvent]:
        """Add this source's factors touching key ``step.k`` to ``graph`` (and any new variables to
        ``values``); return the events of this step (rejections, skips)."""
        ...


@runtime_checkable
class ReplacingFactorSource(Protocol):
    """A source that replaces factors it added earlier (smart factors, which cannot change in place): the fusion
    removes ``factors_to_remove()`` (asked after ``add_to``) with the step's update and then hands the update's new
    factor slots to ``placed``."""

    def add_to(self, step: KeyframeStep, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> list[RunEvent]:
        """As :meth:`FactorSource.add_to`."""
        ...

    def factors_to_remove(self) -> list[int]:
        """Smoother slots of this source's factors to remove with this step's update."""
        ...

    def placed(self, new_factor_indices: list[int]) -> None:
        """The slots of every factor of this step's graph, in graph order, after a successful update."""
        ...
