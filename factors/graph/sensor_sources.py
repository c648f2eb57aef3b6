"""The factor sources of the optional sensors the graph fuses (``sensor_selection.sensors_to_use``), by name."""
from __future__ import annotations

from hybrid_tio.core.sequence import Sequence
from hybrid_tio.factors.graph.wheel_source import WheelSource
from hybrid_tio.factors.graph_config import GraphConfig


def sensor_sources(seq: Sequence, used: tuple[str, ...], cfg: GraphConfig) -> dict[str, WheelSource]:
    """Name -> factor source for each used optional sensor (``wheel``: camera clock already)."""
    sources = {}
    if "wheel" in used:
        sources["wheel"] = WheelSource(seq.wheel, seq.sensors.wheel, cfg.wheel)
    return sources
