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
    displacement_sigma_fraction: float = 0.04
    """Sigma of the ZUPT-INS displacement between stances per axis, fraction of its length, added to the growth of
    the filter's position sigma. Per-stride errors of the ZUPT-INS on the suite's hand-held train and validation
    walks (``benchmarks/foot_separation.py data/suite_v2 --split train --split validation``): pooled RMS 5.6 cm
    along and 4.0 cm across the track for 1.07 m strides (1.5-10 cm per walk). With the heading state, graph ATE
    with the shipped network on hh_corridor_4 / hh_library_5 (validation) and a 160 s development office walk
    (seed 9811): 0.139 / 0.279 / 0.091 m at 0.02, 0.132 / 0.242 / 0.096 m at 0.04, 0.150 / 0.217 / 0.102 m at 0.06."""
    displacement_floor_m: float = 0.01
    """Floor on the displacement sigma per axis, m."""
    displacement_huber_k: float | None = None
    """Huber kernel width on the whitened displacement error; None: Gaussian. Whitened by the default sigmas, the
    along-track stride errors are heavy-tailed: median |z| 0.19 against a Gaussian's 0.674, RMS 1.18, |z| p90 1.35
    (``benchmarks/foot_separation.py runs/s27/suite --split train --split validation``, paper-plus's 10 hand-held
    walks). A tight core with this kernel (``displacement_sigma_fraction`` 0, the 1 cm floor, ``huber_k`` 1.345),
    tested on those walks with the shipped network by a rule set before the runs (geometric-mean graph ATE ratio
    <= 0.97, no walk above +15 %), gave 1.014 and +35 % (hh_office_1 0.300 -> 0.405 m; hh_storage_1 0.123 -> 0.090
    m), so it is not the default (2026-12-25). With oracle measurements on three development walks it had cut ATE
    (0.059 / 0.205 / 0.186 -> 0.045 / 0.049 / 0.158 m); the network's factors do not carry that over."""
    heading_rate_sigma_rad_s: float = 0.01
    """Random walk of the ZUPT-INS frame's heading between stances, as a drift rate, rad s^-1: consecutive heading
    states differ by a sigma of this x the time between their stances. The ZUPT-INS cannot see its foot gyro's z
    bias, so its yaw drifts: up to 0.45 deg/s (7.8e-3 rad s^-1) on the hand-held train and validation walks
    (``benchmarks/foot_separation.py``). Graph ATE on the walks of ``displacement_sigma_fraction``, at 0.04:
    0.131 / 0.371 / 0.127 m at 0.003, 0.132 / 0.242 / 0.096 m at 0.01; with the heading fed in from the body as a
    measurement instead (the design before, sigma 0.02 rad, fraction 0.02): 0.112 / 0.427 / 0.138 m. The random walk
    is consistent: the ZUPT-INS frame's true heading (``yaw(R_truth R_filter^T)`` at each stance) moves between
    consecutive stances at an RMS rate of 0.0099 rad s^-1 on paper-plus's hand-held train and validation walks (747
    stance pairs), and consecutive rates are nearly uncorrelated (lag-1 autocorrelation +0.15), so a drift-rate
    state held over strides would not fit (``benchmarks/foot_separation.py runs/s27/suite --split train --split
    validation``)."""
    heading_strides: int = 10
    """Recent strides whose body and foot displacements give a new chain's first heading guess (least-squares
    angle); the guess is only a linearisation point."""
    min_strides: int = 3
    """A chain of displacement factors starts once this many strides longer than ``min_stride_m`` give the
    guess, with a stride at least that long (its heading is then observable)."""
    min_stride_m: float = 0.3
    """Horizontal foot displacement for a stride to count towards the heading guess, m."""
    process_min_samples: int = 6000
    """A foot IMU with at least this many samples runs its ZUPT-INS in a child Python process beside the network
    (``core.child_process``), a shorter one in a thread. The filter's loop holds the GIL (3.3 s for the 60 s,
    12,000-sample timing walk of ``benchmarks/bench_graph.py``), so in a thread it shares one core with the offset
    search and the network's Python; the child takes the other core, after a start of about 2.4 s of CPU there
    (importing filterpy and scipy). 0: always a child."""

    def check(self, where: str) -> None:
        """Raise ``ConfigError`` naming the first field out of range."""
        require(self, where, positive(self, "height_m", "anchor_sigma_xy_m", "anchor_sigma_z_m", "r_max_m",
                                      "bound_sigma_m", "displacement_floor_m", "heading_rate_sigma_rad_s",
                                      "heading_strides", "min_strides", "min_stride_m") + [
            ("displacement_sigma_fraction", self.displacement_sigma_fraction >= 0, "must be >= 0"),
            ("process_min_samples", self.process_min_samples >= 0, "must be >= 0"),
            ("displacement_huber_k", self.displacement_huber_k is None or self.displacement_huber_k > 0,
             "must be > 0 or null (Gaussian)")])
