"""Why the graph marginalises in batches: GTSAM's fixed-lag smoother on a bare Pose3 chain.

Keys at 15 Hz chained by between factors (and a 3-key skip factor). Prints the median time of one update
(with the newest estimate) against the smoother's lag, for plain ISAM2 (nothing marginalised), and for a 5 s
lag whose keys leave in 1 s and 2 s buckets (``smoother.marginalize_every_s``); then the time of the marginals
of keys 60-74 of a 200-key chain after one update: the first pays the Bayes tree's shortcut.

Usage: ``python benchmarks/bench_fixed_lag.py [--keys 600]``
"""
from __future__ import annotations

import argparse
import math
import time

import gtsam
import numpy as np

X = gtsam.symbol_shorthand.X
HZ = 15.0
NOISE = gtsam.noiseModel.Isotropic.Sigma(6, 0.01)
STEP = gtsam.Pose3(gtsam.Rot3.Rz(0.01), np.array([0.1, 0.0, 0.0]))


def _params() -> gtsam.ISAM2Params:
    p = gtsam.ISAM2Params()
    p.setRelinearizeThreshold(0.01)
    p.relinearizeSkip = 1
    return p


def _factors(k: int, rng: np.random.Generator) -> gtsam.NonlinearFactorGraph:
    """Key k's factors: a noisy step from k-1, and the exact three-step motion from k-3."""
    g = gtsam.NonlinearFactorGraph()
    g.add(gtsam.BetweenFactorPose3(X(k - 1), X(k), STEP.retract(rng.normal(0, 0.01, 6)), NOISE))
    if k > 3:
        g.add(gtsam.BetweenFactorPose3(X(k - 3), X(k), STEP.compose(STEP).compose(STEP), NOISE))
    return g


def chain(keys: int, lag_s: float | None, bucket_s: float = 0.0) -> tuple[list[float], object]:
    """Per-update times (ms) after the first 200 keys, and the smoother (None lag: plain ISAM2; ``bucket_s``: keys
    stamped with the start of their bucket, the lag half a bucket past the whole buckets that cover ``lag_s``, as
    ``factors.smoother`` does)."""
    if lag_s is None:
        sm = gtsam.ISAM2(_params())
    else:
        gtsam_lag = (math.ceil(lag_s / bucket_s - 1e-9) + 0.5) * bucket_s if bucket_s else lag_s
        sm = gtsam.IncrementalFixedLagSmoother(gtsam_lag, _params())
    g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
    g.add(gtsam.PriorFactorPose3(X(0), gtsam.Pose3(), NOISE))
    v.insert(X(0), gtsam.Pose3())
    sm.update(g, v) if lag_s is None else sm.update(g, v, {X(0): 0.0})
    pose, times, rng = gtsam.Pose3(), [], np.random.default_rng(0)
    for k in range(1, keys):
        g, v = _factors(k, rng), gtsam.Values()
        pose = pose.compose(STEP)
        v.insert(X(k), pose)
        t = k / HZ if not bucket_s else np.floor(k / HZ / bucket_s) * bucket_s
        tic = time.perf_counter()
        sm.update(g, v) if lag_s is None else sm.update(g, v, {X(k): t})
        sm.calculateEstimatePose3(X(k))
        times.append(1e3 * (time.perf_counter() - tic))
    return times[200:], sm


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keys", type=int, default=600, help="keys per chain")
    args = ap.parse_args()
    for lag in (1.0, 2.5, 5.0, 10.0):
        print(f"fixed lag {lag:4.1f} s: median update {np.median(chain(args.keys, lag)[0]):.2f} ms")
    print(f"plain ISAM2 (nothing marginalised): median update {np.median(chain(args.keys, None)[0]):.2f} ms")
    for bucket in (1.0, 2.0):
        t = chain(args.keys, 5.0, bucket)[0]
        print(f"fixed lag 5 s in {bucket:g} s buckets: median update {np.median(t):.2f} ms, "
              f"p95 {np.percentile(t, 95):.2f}")
    _, sm = chain(200, 100.0)  # 13 s of keys, none marginalised
    ms = []
    for key in range(60, 75):
        tic = time.perf_counter()
        sm.marginalCovariance(X(key))
        ms.append(1e3 * (time.perf_counter() - tic))
    print("marginals of 15 consecutive old keys after one update, ms: " + " ".join(f"{m:.2f}" for m in ms))


if __name__ == "__main__":
    main()
