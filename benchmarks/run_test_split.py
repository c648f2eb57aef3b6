"""Run every estimator on a suite's test split, for the paper-shaped tables (``hybrid-tio report``).

    python benchmarks/run_test_split.py --data data/suite --out runs/test_split
    hybrid-tio report --runs runs/test_split --out runs/test_split_report

Runs land in ``OUT/<sequence>/<mode>/`` (trajectory.tum, run.json, ...); a run whose run.json says
``ok`` or ``lost`` is kept on a rerun. Prints one JSON line per run (sequence, mode, status, wall_s)
as runs complete. ``--executor ray`` runs them as Ray tasks (``--ray-address`` to join a cluster; the
suite and OUT must be on a file system every node sees); ``--workers N`` local processes otherwise.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from hybrid_tio.app.executor import EXECUTORS, make_executor
from hybrid_tio.app.runner import RunOptions, run
from hybrid_tio.core.manifest import read_manifest
from hybrid_tio.core.sequence import Sequence

MODES = {
    "handheld": ("end2end", "graph", "vinet", "vio", "zupt", "imu"),
    "robot": ("end2end", "graph", "vinet", "vio", "wheel", "imu"),
}
"""Modes per platform: the columns of the paper's Table IV (hand-held) and Table V (robot), plus the floors."""


def plan(data: Path, out: Path, split: str, modes: list[str] | None = None,
         model: str | None = None) -> list[tuple[str, tuple[str, str, str, str | None]]]:
    """Tasks ``("<sequence>/<mode>", (mode, sequence folder, run folder, model folder or None))`` of the split,
    in manifest and table order, without the runs already finished (run.json says ``ok`` or ``lost``)."""
    tasks = []
    for seq_dir in read_manifest(data)[split]:
        for mode in MODES[Sequence.open(seq_dir).platform]:
            if modes and mode not in modes:
                continue
            run_dir = out / seq_dir.name / mode
            done = run_dir / "run.json"
            if done.is_file() and json.loads(done.read_text()).get("status") in ("ok", "lost"):
                continue
            tasks.append((f"{seq_dir.name}/{mode}", (mode, str(seq_dir), str(run_dir), model)))
    return tasks


def run_one(job: tuple[str, str, str, str | None]) -> dict:
    """One run: ``{"sequence", "mode", "status", "wall_s"}`` (status ``failed: ...`` when the runner raised)."""
    mode, seq_dir, run_dir, model = job
    t0 = time.perf_counter()
    try:
        status = run(mode, Path(seq_dir), Path(run_dir), RunOptions(model=Path(model) if model else None))["status"]
    except Exception as exc:  # recorded as failed in run.json by the runner
        status = f"failed: {exc}"
    wall_s = round(time.perf_counter() - t0, 2)
    return {"sequence": Path(seq_dir).name, "mode": mode, "status": status, "wall_s": wall_s}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True, help="suite folder with manifest.yaml")
    ap.add_argument("--out", type=Path, required=True, help="runs folder")
    ap.add_argument("--split", default="test", help="manifest split")
    ap.add_argument("--modes", nargs="*", default=None, help="only these modes")
    ap.add_argument("--model", default=None, help="model folder of the learned modes (default: the shipped one)")
    ap.add_argument("--executor", choices=EXECUTORS, default="local", help="local processes or Ray tasks")
    ap.add_argument("--ray-address", default=None, help="Ray cluster to join ('auto' or HOST:PORT); default: local")
    ap.add_argument("--workers", type=int, default=1, help="local processes (1: this process) or local Ray CPUs")
    args = ap.parse_args()
    tasks = plan(args.data, args.out, args.split, args.modes, args.model)
    with make_executor(args.executor, args.workers, args.ray_address) as ex:
        for res in ex.map(run_one, tasks):  # a worker that died is a failed run, named
            row = res.value if res.ok else {"task": res.name, "status": f"failed: {res.error}"}
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
