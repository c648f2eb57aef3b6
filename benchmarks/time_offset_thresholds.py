"""Choose the time-offset estimator's trust thresholds on training and validation data.

For every train/validation sequence of a suite (``manifest.yaml``), the IMU-free rotations are computed once:
thermal-image rotations (``factors.image_rotation``, ``--source images``), or wheel-odometry windows on the
robots (``factors.wheel_rotation``, ``--source wheel``, with ``TimeOffsetConfig.wheel_window_s`` and
``wheel_sigma_rad``); then for crops of several lengths and for extra IMU
clock shifts (the recorded IMU stamps moved by ``delta``: true offset = the sequence's + ``delta``)
the offset is searched with every trust threshold off, and its evidence is recorded: windows turning by
more than ``turning_rad``, the likelihood gap per window, the total gap, and the error against the truth.

The thresholds printed, per platform, are the grid point that accepts no estimate with an error above
``--tolerance`` and keeps the most good ones (a wrong offset is worse than none: the graph then uses zero and says the
offset is unobservable); the gap per window is then multiplied by ``--margin``. With them, the
estimates kept are shown per platform and crop length, with their errors: RMS, 95th percentile, worst, and the RMS of
``error x sqrt(span)`` (``TimeOffsetConfig.estimate_sigma_root_s``); for the hand-held, the same for the config's
thresholds. The defaults come from ``--tolerance 0.2 --margin 1.2`` (no alias accepted; the offset's sigma covers
the rest).

``--source agreement`` (robots) pairs each crop's wheel estimate with the thermal images' over the same span and
chooses ``TimeOffsetConfig.wheel_agreement_min_separation_per_window``: a wheel estimate that misses the wheel
thresholds is kept when the images' estimate (no thresholds) agrees within ``wheel_agreement_s`` and the wheel gap
per window reaches that value; printed is the edge with no accepted error above ``--tolerance``, and what each
value on a grid above it keeps.

Usage::

    python benchmarks/time_offset_thresholds.py data/suite [--source images|wheel|agreement] [--tolerance 0.035]
        [--json out.json]
    python benchmarks/time_offset_thresholds.py --sequences TRAIN_SEQ...
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
from pathlib import Path

import numpy as np

from hybrid_tio.core.conventions import NS_PER_S
from hybrid_tio.core.manifest import read_manifest
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.factors.clock import images_confirm
from hybrid_tio.factors.graph_config import TimeOffsetConfig
from hybrid_tio.factors.image_rotation import image_rotations
from hybrid_tio.factors.time_offset import OffsetEstimate, estimate_time_offset, shift_imu
from hybrid_tio.factors.wheel_rotation import wheel_rotations

CROPS_S: tuple[float | None, ...] = (8.0, 12.0, 20.0, 40.0, None)
"""Crop lengths, s (None: the whole sequence); short crops stand for short recordings."""
DELTAS_S: tuple[float, ...] = (0.0, 1.2, -0.7, 1.9)
"""Extra IMU clock shifts, s (the suite's misaligned sequences have 1-2 s)."""
STARTS = 3
"""Crops of one length per sequence, evenly spread."""


def rotations(seq: Sequence, cfg: TimeOffsetConfig, source: str) -> list:
    """The IMU-free rotation windows of ``seq`` from ``source`` (images; wheel: none without wheel odometry)."""
    if source == "images":
        return image_rotations(seq.thermal, seq.sensors.thermal)
    if seq.wheel is None or seq.sensors.wheel is None:
        return []
    return wheel_rotations(seq.wheel, seq.sensors.wheel, cfg.wheel_window_s, cfg.wheel_sigma_rad)


def evidence(seq: Sequence, cfg: TimeOffsetConfig, source: str = "images",
             span_s: tuple[float, float] | None = None, rots: list | None = None) -> list[dict]:
    """Offset estimates with all trust thresholds off, for every crop and shift of ``seq``; the crops are laid over
    ``span_s`` (s, default: the source's own windows), so that two sources' rows can be paired. ``rots``: the
    source's rotation windows when already computed."""
    rots = rotations(seq, cfg, source) if rots is None else rots
    if len(rots) < 3:
        return []
    truth = float(seq.truth.get("time_offset_imu_s", 0.0))
    open_cfg = dataclasses.replace(cfg, min_separation=0.0, min_separation_per_window=0.0)
    t_end = np.array([m.t1_ns for m in rots]) / NS_PER_S
    t0, t1 = (t_end[0], t_end[-1]) if span_s is None else span_s
    rows = []
    for crop in CROPS_S:
        length = t1 - t0 if crop is None else crop
        if length > t1 - t0 + 1e-9:
            continue
        starts = [t0] if crop is None else np.linspace(t0, t1 - length, STARTS)
        for s in starts:
            sel = [m for m, t in zip(rots, t_end) if s <= t <= s + length]
            for delta in DELTAS_S:
                imu = shift_imu(seq.imu, -delta)  # recorded stamps + delta
                est = estimate_time_offset(sel, imu, open_cfg)
                error = est.offset_s - (truth + delta) if est.observable else float("nan")
                rows.append({"sequence": seq.name, "platform": seq.platform, "crop_s": float(length),
                             "start_s": float(s), "delta_s": delta, "windows": len(sel), "span_s": est.span_s,
                             "turning": est.turning,
                             "separation": est.separation, "per_window": est.separation / max(len(sel), 1),
                             "inside": est.observable, "error_s": error, "found_s": est.found_s})
    return rows


def accepted(rows: list[dict], min_turning: int, per_window: float, total: float) -> np.ndarray:
    """Mask of the estimates the thresholds would mark observable."""
    return np.array([r["inside"] and r["turning"] >= min_turning and r["per_window"] >= per_window
                     and r["separation"] >= total for r in rows], dtype=bool)


def choose(rows: list[dict], tolerance: float, total: float) -> tuple[int, float]:
    """The grid point (min_turning, per_window) with no accepted error above ``tolerance`` that keeps
    the most good estimates (ties: the larger thresholds)."""
    good = np.array([r["inside"] and abs(r["error_s"]) <= tolerance for r in rows])
    best = None
    for n in range(0, 301, 10):
        for pw in np.arange(0.0, 10.01, 0.25):
            acc = accepted(rows, n, pw, total)
            if (acc & ~good).any():
                continue
            key = (int((acc & good).sum()), n, pw)
            if best is None or key[0] > best[0]:
                best = key
    return (best[1], float(best[2])) if best else (300, 10.0)


def error_summary(rows: list[dict], acc: np.ndarray) -> str:
    """The accepted estimates' errors: RMS, 95th percentile and worst, ms, and the RMS of ``error x sqrt(span_s)``
    (s^1.5, ``TimeOffsetConfig.estimate_sigma_root_s``)."""
    err = np.array([r["error_s"] for r in rows])[acc]
    if not err.size:
        return "none accepted"
    text = (f"error RMS {1e3 * np.sqrt(np.mean(err**2)):.1f} ms, p95 {1e3 * np.percentile(np.abs(err), 95):.1f} ms, "
            f"worst {1e3 * np.abs(err).max():.1f} ms")
    if any("span_s" not in r for r in rows):  # a --json written before the rows had their span
        return text + ", no span_s in the rows"
    rooted = err * np.sqrt(np.array([r["span_s"] for r in rows])[acc])
    return text + f", RMS of error x sqrt(span) {np.sqrt(np.mean(rooted**2)):.3f}"


def paired_evidence(seq: Sequence, cfg: TimeOffsetConfig) -> list[dict]:
    """A robot's wheel rows (``evidence``), each with the thermal images' search over the same crop and shift
    (``images_inside``, ``images_found_s``); none without wheel odometry."""
    wheel = rotations(seq, cfg, "wheel")
    if len(wheel) < 3:
        return []
    t_end = np.array([m.t1_ns for m in wheel]) / NS_PER_S
    rows = evidence(seq, cfg, "wheel", rots=wheel)
    images = evidence(seq, cfg, "images", span_s=(t_end[0], t_end[-1]))
    if len(images) != len(rows):  # too few image windows: no pairs
        return []
    for r, i in zip(rows, images):
        r["images_inside"], r["images_found_s"] = i["inside"], i["found_s"]
    return rows


def agreed(rows: list[dict], cfg: TimeOffsetConfig, per_window: float) -> np.ndarray:
    """Mask of the wheel estimates the images confirm (``factors.clock.images_confirm``, with its gap per window
    set to ``per_window``)."""
    at = dataclasses.replace(cfg, wheel_agreement_min_separation_per_window=per_window)
    return np.array([images_confirm(OffsetEstimate(0.0, False, 1.0, r["separation"], r["windows"], r["found_s"],
                                                   r["inside"]),
                                    OffsetEstimate(0.0, False, 1.0, 0.0, 0, r["images_found_s"], r["images_inside"]),
                                    at) for r in rows], dtype=bool)


def choose_agreement(rows: list[dict], cfg: TimeOffsetConfig, tolerance: float) -> float:
    """The smallest gap per window (grid step 0.25) whose confirmed estimates, with those the wheel thresholds
    accept alone, hold no error above ``tolerance``."""
    good = np.array([r["inside"] and abs(r["error_s"]) <= tolerance for r in rows])
    alone = accepted(rows, cfg.wheel_min_turning_windows, cfg.wheel_min_separation_per_window, cfg.min_separation)
    for pw in np.arange(0.0, cfg.wheel_min_separation_per_window + 1e-9, 0.25):
        if not ((alone | agreed(rows, cfg, pw)) & ~good).any():
            return float(pw)
    return cfg.wheel_min_separation_per_window


def report_agreement(rows: list[dict], cfg: TimeOffsetConfig, tolerance: float) -> None:
    """Print the agreement threshold's edge, and what it and larger values keep, in all and per crop length."""
    good = np.array([r["inside"] and abs(r["error_s"]) <= tolerance for r in rows])
    alone = accepted(rows, cfg.wheel_min_turning_windows, cfg.wheel_min_separation_per_window, cfg.min_separation)
    edge = choose_agreement(rows, cfg, tolerance)
    print(f"  robot: wheel thresholds alone accept {int(alone.sum())} of {len(rows)} ({int(good.sum())} good); "
          f"with the images agreeing within {1e3 * cfg.wheel_agreement_s:.0f} ms the edge with no error above "
          f"{1e3 * tolerance:.0f} ms is a wheel gap per window of {edge:.2f}")
    for pw in sorted({edge, 1.0, 2.0, 3.0, 4.0, 5.0} - {v for v in (1.0, 2.0, 3.0, 4.0, 5.0) if v < edge}):
        acc = alone | agreed(rows, cfg, pw)
        err = np.array([abs(r["error_s"]) for r in rows])[acc]
        per_crop = ", ".join(f"{crop:g} s {int((acc & np.array([r['crop_s'] == crop for r in rows])).sum())}"
                             for crop in CROPS_S[:-1])
        print(f"    gap per window {pw:.2f}: {int(acc.sum())} accepted, {int((acc & ~good).sum())} wrong, worst "
              f"{1e3 * err.max():.1f} ms ({per_crop})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("suite", type=Path, nargs="?", help="suite folder with manifest.yaml (train + validation used)")
    ap.add_argument("--sequences", type=Path, nargs="*", default=[], help="or: these training sequences")
    ap.add_argument("--source", choices=("images", "wheel", "agreement"), default="images",
                    help="rotations compared with the gyro: thermal images, or wheel odometry (robots), or wheel "
                         "estimates confirmed by the images (robots)")
    ap.add_argument("--tolerance", type=float, default=0.035,
                    help="largest error of a trusted estimate, s (default: about half a 15 Hz frame interval)")
    ap.add_argument("--margin", type=float, default=1.0, help="multiplier on the gap per window found")
    ap.add_argument("--json", type=Path, default=None, help="write every estimate here")
    ap.add_argument("--from-json", type=Path, default=None, help="reuse the estimates a previous run wrote with --json")
    args = ap.parse_args()
    cfg = TimeOffsetConfig()
    if args.from_json is not None:
        rows = json.loads(args.from_json.read_text())
        paths = sorted({r["sequence"] for r in rows})
    else:
        if args.suite is not None:
            splits = read_manifest(args.suite)
            paths = [*splits.get("train", []), *splits.get("val", [])]
        else:
            paths = args.sequences
        if not paths:
            ap.error("give a suite folder or --sequences")
        if args.source == "agreement":
            rows = [r for path in paths for r in paired_evidence(Sequence.open(path), cfg)]
        else:
            rows = [r for path in paths for r in evidence(Sequence.open(path), cfg, args.source)]
    print(f"{len(rows)} estimates ({args.source}) from {len(paths)} sequences ({args.suite or 'listed'}), "
          f"load average {os.getloadavg()[0]:.1f}")
    if args.source == "agreement":
        report_agreement(rows, cfg, args.tolerance)
        if args.json:
            args.json.write_text(json.dumps(rows, indent=1) + "\n")
        return
    good = np.array([r["inside"] and abs(r["error_s"]) <= args.tolerance for r in rows])
    for platform in sorted({r["platform"] for r in rows}):
        sel = [r for r in rows if r["platform"] == platform]
        mask = np.array([r["platform"] == platform for r in rows])
        n, pw = choose(sel, args.tolerance, cfg.min_separation)
        acc = mask & accepted(rows, n, pw * args.margin, cfg.min_separation)
        print(f"  {platform}: thresholds with no accepted error above {1e3 * args.tolerance:.0f} ms: "
              f"min_turning_windows {n}, min_separation_per_window {pw:.2f} (x{args.margin}: {pw * args.margin:.2f}); "
              f"{int(acc.sum())} of {int(mask.sum())} accepted ({int((mask & good).sum())} good), "
              f"{error_summary(rows, acc)}")
        if platform == "handheld":
            now = mask & accepted(rows, cfg.min_turning_windows, cfg.min_separation_per_window, cfg.min_separation)
            print(f"    the config's (min_turning_windows {cfg.min_turning_windows}, min_separation_per_window "
                  f"{cfg.min_separation_per_window:g}): {int(now.sum())} accepted, {int((now & ~good).sum())} with an "
                  f"error above {1e3 * args.tolerance:.0f} ms, {error_summary(rows, now)}")
        for crop in CROPS_S[:-1]:
            c = mask & np.array([r["crop_s"] == crop for r in rows])
            print(f"    {crop:g} s crops: {int((c & acc).sum())} of {int(c.sum())} accepted, "
                  f"{int((c & good).sum())} good")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
