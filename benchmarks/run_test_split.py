"""Run every estimator on a suite's test split, for the paper-shaped tables (``hybrid-tio report``).

    python benchmarks/run_test_split.py --data data/suite --out runs/test_split
    hybrid-tio report --runs runs/test_split --out runs/test_split_report

Runs land in ``OUT/<sequence>/<mode>/`` (trajectory.tum, run.json, ...); a run whose run.json says
``ok`` or ``lost`` is kept on a rerun. Prints one JSON line per run (mode, sequence, status, wall_s).
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from hybrid_tio.app.runner import RunOptions, run
from hybrid_tio.core.manifest import read_manifest
from hybrid_tio.core.sequence import Sequence

MODES = {
    "handheld": ("end2end", "graph", "vinet", "vio", "zupt", "imu"),
    "robot": ("end2end", "graph", "vinet", "vio", "wheel", "imu"),
}
"""Modes per platform: the columns of the paper's Table IV (hand-held) and Table V (robot), plus the floors."""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True, help="suite folder with manifest.yaml")
    ap.add_argument("--out", type=Path, required=True, help="runs folder")
    ap.add_argument("--split", default="test", help="manifest split")
    ap.add_argument("--modes", nargs="*", default=None, help="only these modes")
    args = ap.parse_args()
    for seq_dir in read_manifest(args.data)[args.split]:
        platform = Sequence.open(seq_dir).platform
        for mode in MODES[platform]:
            if args.modes and mode not in args.modes:
                continue
            out = args.out / seq_dir.name / mode
            done = out / "run.json"
            if done.is_file() and json.loads(done.read_text()).get("status") in ("ok", "lost"):
                continue
            t0 = time.perf_counter()
            try:
                status = run(mode, seq_dir, out, RunOptions())["status"]
            except Exception as exc:  # recorded as failed in run.json by the runner
                status = f"failed: {exc}"
            wall_s = round(time.perf_counter() - t0, 2)
            print(json.dumps({"sequence": seq_dir.name, "mode": mode, "status": status, "wall_s": wall_s}), flush=True)


if __name__ == "__main__":
    main()
