"""The factor sources of the optional sensors the graph fuses (``sensor_selection.sensors_to_use``), by name."""
from __future__ import annotations

from hybrid_tio.core.sequence import ImuData, Sequence
from hybrid_tio.factors.graph.camera_source import CameraSource, camera_source
from hybrid_tio.factors.graph.wheel_source import WheelSource
from hybrid_tio.factors.graph_config import GraphConfig


def sensor_sources(seq: Sequence, used: tuple[str, ...], cfg: GraphConfig,
                   imu: ImuData) -> dict[str, WheelSource | CameraSource]:
    """Name -> factor source for each used optional sensor (``wheel``: camera clock already; ``rgb``: the
    ``cfg.camera`` tracks, ``imu`` the body IMU on the camera clock)."""
    sources: dict[str, WheelSource | CameraSource] = {}
    if "wheel" in used:
        sources["wheel"] = WheelSource(seq.wheel, seq.sensors.wheel, cfg.wheel)
    if "rgb" in used:
        sources["rgb"] = camera_source(seq, imu, cfg.camera)
    return sources
