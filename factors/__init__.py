"""GTSAM factors, sliding-window smoother, zero-velocity detection, classical estimators."""
