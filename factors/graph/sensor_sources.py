"""The factor sources of the optional sensors the graph fuses (``sensor_selection.sensors_to_use``), by name."""
from __future__ import annotations

from hybrid_tio.core.conventions import NS_PER_S
from hybrid_tio.core.sequence import ImuData, Sequence
from hybrid_tio.factors.graph.camera_source import CameraSource, camera_source
from hybrid_tio.factors.graph.foot_source import FootSource
from hybrid_tio.factors.graph.wheel_source import WheelSource
from hybrid_tio.factors.graph_config import GraphConfig
from hybrid_tio.factors.time_offset import shift_imu


def sensor_sources(seq: Sequence, used: tuple[str, ...], cfg: GraphConfig,
                   imu: ImuData) -> dict[str, WheelSource | CameraSource | FootSource]:
    """Name -> factor source for each used optional sensor (``wheel``: camera clock already; ``rgb``: the
    ``cfg.camera`` tracks, ``imu`` the body IMU on the camera clock; ``foot``: the foot IMU moved by the body
    IMU's shift, the two sharing a clock)."""
    sources: dict[str, WheelSource | CameraSource | FootSource] = {}
    if "wheel" in used:
        sources["wheel"] = WheelSource(seq.wheel, seq.sensors.wheel, cfg.wheel)
    if "rgb" in used:
        sources["rgb"] = camera_source(seq, imu, cfg.camera)
    if "foot" in used:
        offset_s = int(seq.imu.stamps_ns[0] - imu.stamps_ns[0]) / NS_PER_S
        sources["foot"] = FootSource(shift_imu(seq.foot_imu, offset_s), seq.sensors.foot_imu, cfg.foot,
                                     str(seq.root / "foot_imu" / "data.csv"))
    return sources
