"""Config of the foot IMU in the graph (hand-held): ``GraphConfig.foot``, dotted keys ``foot.*``."""
from __future__ import annotations

from dataclasses import dataclass

from hybrid_tio.core.config_tree import positive, require


@dataclass
class FootFactorConfig:
    """Foot states at the stance epochs of the foot ZUPT-INS (``run --mode zupt``'s detector and filter, defaults
    of ``ZuptConfig``), chained by its displacement between stances and tied to the body keyframe after each stance
    (``factors.foot_factors``). Separation figures from the truth of the suite's train and validation hand-held
    sequences (``benchmarks/foot_separation.py``: height 1.322 m, body-axis offset (0.013, -0.090) m, spread
    0.052 / 0.023 / 0.015 m, largest distance from the centre 0.25 m)."""

    height_m: float = 1.32
    """Height of the body (IMU) above the stance foot IMU, m (world z)."""
    offset_x_m: float = 0.01
    """Mean offset of the stance foot along the body's horizontal x axis, m."""
    offset_y_m: float = -0.09
    """Mean offset of the stance foot along the body's horizontal y axis, m (the simulator's foot IMU is on the right
    foot: -0.09)."""
    anchor_sigma_xy_m: float = 0.06
    """Sigma of the Gaussian separation on each horizontal axis, m (spread 0.052 m along the walk)."""
    anchor_sigma_z_m: float = 0.02
    """Sigma of the Gaussian separation vertically, m (spread 0.015 m)."""
    r_max_m: float = 0.3
    """Radius of the separation bound about the anchor centre, m (largest distance on train/validation: 0.25 m)."""
    bound_sigma_m: float = 0.01
    """Sigma of the excess beyond ``r_max_m``, m (a near-hard bound)."""
    displacement_sigma_fraction: float = 0.02
    """Sigma of the ZUPT-INS displacement between stances per axis, fraction of its length (ZUPT distance errors are
    1-2 %), added to the growth of the filter's position sigma."""
    displacement_floor_m: float = 0.01
    """Floor on the displacement sigma per axis, m."""
    heading_sigma_rad: float = 0.02
    """Sigma of the ZUPT-INS-to-world heading used to rotate a displacement, rad (across-track sigma = this x
    length): the heading comes from the body (averaged over ``heading_strides``), the foot gives distance and
    height. Graph ATE with the network on train hh_library_3 / validation hh_corridor_4: 0.232 / 0.256 m with
    0.02, 0.286 / 0.308 m with 0.05, 0.378 m with 0.2 (ZUPT baseline 0.248 / 0.247 m)."""
    heading_strides: int = 10
    """Recent strides whose body and foot displacements give that heading (least-squares angle)."""
    min_strides: int = 3
    """Displacement factors start once this many strides longer than ``min_stride_m`` give the heading."""
    min_stride_m: float = 0.3
    """Horizontal foot displacement for a stride to count towards the heading, m."""

    def check(self, where: str) -> None:
        """Raise ``ConfigError`` naming the first field out of range."""
        require(self, where, positive(self, "height_m", "anchor_sigma_xy_m", "anchor_sigma_z_m", "r_max_m",
                                      "bound_sigma_m", "displacement_floor_m", "heading_sigma_rad", "heading_strides",
                                      "min_strides", "min_stride_m") + [
            ("displacement_sigma_fraction", self.displacement_sigma_fraction >= 0, "must be >= 0")])
