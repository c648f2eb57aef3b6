"""hybrid-tio: thermal-inertial odometry with DeepTIO, learned covariances and a GTSAM factor graph."""

__version__ = "0.1.0"
