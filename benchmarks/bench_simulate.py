"""Speed and disk use of ``simulate_sequence``; prints one JSON object.

    python benchmarks/bench_simulate.py                       # 60 s hand-held corridor, compact rig
    python benchmarks/bench_simulate.py --paper-rig --duration 5
    python benchmarks/bench_simulate.py --platform robot --scenario lab

Reports wall time, the real-time factor (sequence seconds per wall second), the process CPU time (all
threads; the honest figure on a shared, loaded machine, whose load average is printed too), disk bytes
per minute of sequence and, per stage (ray casting, thermal render, RGB render, PNG writing, the rest), the CPU time,
measured with ``time.thread_time`` wrappers around the stage functions.
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from hybrid_tio.sim import simulate as sim_mod
from hybrid_tio.sim.config import CameraRigConfig, SimConfig, paper_rig


class _StageTimer:
    """Accumulates the CPU time spent in stage functions, patched in for the duration of a ``with`` block."""

    STAGES = {"raycast": (sim_mod, "cast"), "thermal_render": (sim_mod.ThermalCamera, "render"),
              "rgb_render": (sim_mod.RgbCamera, "render"), "png_write": (sim_mod.SequenceWriter, "add_frame")}

    def __init__(self) -> None:
        self.totals = {name: 0.0 for name in self.STAGES}
        self._saved: list[tuple[object, str, object]] = []

    def _wrap(self, name: str, fn):
        def timed(*a, **k):
            t0 = time.thread_time()  # CPU time of the calling thread: stages run in parallel threads
            try:
                return fn(*a, **k)
            finally:
                self.totals[name] += time.thread_time() - t0
        return timed

    def __enter__(self) -> "_StageTimer":
        for name, (owner, attr) in self.STAGES.items():
            fn = getattr(owner, attr)
            self._saved.append((owner, attr, fn))
            setattr(owner, attr, self._wrap(name, fn))
        return self

    def __exit__(self, *exc) -> None:
        for owner, attr, fn in self._saved:
            setattr(owner, attr, fn)


def _folder_bytes(root: Path) -> int:
    return sum(p.stat().st_size for p in root.rglob("*") if p.is_file())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=60.0, help="sequence length, s")
    ap.add_argument("--platform", choices=["handheld", "robot"], default="handheld")
    ap.add_argument("--scenario", default="corridor")
    ap.add_argument("--condition", default="benign")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--paper-rig", action="store_true", help="paper sizes and rates instead of the compact default")
    ap.add_argument("--out", type=Path, default=None, help="keep the sequence here (default: temporary folder)")
    args = ap.parse_args()

    rig = paper_rig(args.platform) if args.paper_rig else CameraRigConfig()
    cfg = SimConfig(scenario=args.scenario, platform=args.platform, condition=args.condition, duration_s=args.duration,
                    seed=args.seed, cameras=rig)
    with tempfile.TemporaryDirectory() as tmp, _StageTimer() as timer:
        out = args.out or Path(tmp) / "seq"
        load = os.getloadavg()[0]
        t0, c0 = time.perf_counter(), time.process_time()
        sim_mod.simulate_sequence(cfg, out, progress=False)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        size = _folder_bytes(out)
    frames = int(args.duration * rig.thermal_rate_hz) + 1
    stages = {k: round(v, 3) for k, v in timer.totals.items()}
    stages["other"] = round(cpu - sum(timer.totals.values()), 3)  # scene, motion, IMU, CSV/TUM writing
    print(json.dumps({
        "platform": args.platform, "scenario": args.scenario, "condition": args.condition,
        "thermal_size": f"{rig.width}x{rig.height}", "thermal_rate_hz": rig.thermal_rate_hz,
        "rgb_size": f"{rig.rgb_width or rig.width}x{rig.rgb_height or rig.height}", "rgb_rate_hz": rig.thermal_rate_hz / rig.rgb_every,
        "duration_s": args.duration, "thermal_frames": frames, "wall_s": round(wall, 3),
        "realtime_factor": round(args.duration / wall, 2), "cpu_s": round(cpu, 3),
        "realtime_factor_cpu": round(args.duration / cpu, 2), "load_average_1min": round(load, 2), "ms_per_thermal_frame": round(1000 * wall / frames, 2),
        "disk_bytes": size, "disk_mb_per_min": round(size / 1e6 * 60.0 / args.duration, 2),
        "stages_cpu_s": stages, "cpu_count": os.cpu_count(),
    }, indent=1))


if __name__ == "__main__":
    main()
