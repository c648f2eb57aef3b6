"""Speed and disk use of ``simulate_sequence``; prints one JSON object.

    python benchmarks/bench_simulate.py --duration 40                  # 40 s hand-held corridor, compact rig
    python benchmarks/bench_simulate.py --duration 40 --baseline db3cec2   # the same, then at an older commit
    python benchmarks/bench_simulate.py --paper-rig --duration 5
    python benchmarks/bench_simulate.py --platform robot --scenario lab

Reports wall time, the real-time factor (sequence seconds per wall second), the CPU time of this process and of its
camera-chain children (the honest figure on a shared, loaded machine), ``uptime``'s load averages before and after
the run, disk bytes per minute of sequence and, per stage (ray casting, thermal render, RGB render, PNG writing, the
rest), the CPU time, measured with ``time.thread_time`` wrappers around the stage functions that add into shared
memory (so the forked camera chains report theirs); per camera chain, its CPU time; and, since a loaded machine
hides what parallel chains gain, an *estimate* of the wall time on an idle 2-core machine: the longest chain or half
of all per-frame work, whichever is larger, plus the rest counted as serial. ``--baseline REV`` then runs the bench
script of commit ``REV`` on that commit's code (``git archive`` into a temporary folder) with the same arguments, and
prints both.
``--png-options`` adds the encode time (CPU ms per frame) and size of the sequence's first 100 thermal and RGB frames
under a few lossless PNG settings, the writer's (``PNG_PARAMS``) among them, each checked to decode bit-identically.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import ClassVar

import cv2
import numpy as np

from hybrid_tio.core.writer import PNG_PARAMS
from hybrid_tio.sim import simulate as sim_mod
from hybrid_tio.sim.config import CameraRigConfig, SimConfig, paper_rig

REPO = Path(__file__).resolve().parents[1]


class _StageTimer:
    """Accumulates the CPU time spent in stage functions, patched in for the duration of a ``with`` block; ray casts
    are told apart by the camera (``thermal_K``: the thermal camera's intrinsics)."""

    STAGES: ClassVar[dict[str, tuple[object, str]]] = {
        "raycast": (sim_mod, "cast"), "thermal_render": (sim_mod.ThermalCamera, "render"),
        "rgb_render": (sim_mod.RgbCamera, "render"), "png_write": (sim_mod.SequenceWriter, "add_frame")}
    SLOTS = ("raycast_thermal", "raycast_rgb", "thermal_render", "rgb_render", "png_write")

    def __init__(self, thermal_K: np.ndarray) -> None:
        self.thermal_K = np.asarray(thermal_K)
        self._shared = mp.get_context("fork").Array("d", len(self.SLOTS))  # forked chains add into it
        self._saved: list[tuple[object, str, object]] = []

    @property
    def totals(self) -> dict[str, float]:
        return dict(zip(self.SLOTS, self._shared[:]))

    def _wrap(self, name: str, fn):
        def timed(*a, **k):
            slot = self.SLOTS.index(name if name != "raycast" else
                                    "raycast_thermal" if np.array_equal(a[2], self.thermal_K) else "raycast_rgb")
            t0 = time.thread_time()  # CPU time of the calling thread: stages run in parallel
            try:
                return fn(*a, **k)
            finally:
                with self._shared.get_lock():
                    self._shared[slot] += time.thread_time() - t0
        return timed

    def __enter__(self) -> _StageTimer:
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


def _uptime() -> str:
    """``uptime``'s line (load averages over 1, 5 and 15 min), or the same figures from ``os.getloadavg``."""
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "load average: " + ", ".join(f"{x:.2f}" for x in os.getloadavg())


def _cpu_s() -> float:
    """CPU seconds of this process plus its waited-for children (user + system)."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _baseline(rev: str, argv: list[str]) -> dict:
    """The bench script of commit ``rev`` run on that commit's code with ``argv``; its JSON output."""
    with tempfile.TemporaryDirectory() as tmp:
        archive = subprocess.run(["git", "-C", str(REPO), "archive", rev, "hybrid_tio", "benchmarks/bench_simulate.py"],
                                 capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        env = {**os.environ, "PYTHONPATH": tmp}
        out = subprocess.run([sys.executable, str(Path(tmp) / "benchmarks" / "bench_simulate.py"), *argv],
                             capture_output=True, text=True, check=True, env=env, cwd=tmp).stdout
    return json.loads(out)


PNG_OPTIONS = {
    "level 1, adaptive filters (before)": [cv2.IMWRITE_PNG_COMPRESSION, 1],
    "level 0 (stored)": [cv2.IMWRITE_PNG_COMPRESSION, 0],
    "level 1, Huffman only": [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_STRATEGY,
                              cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY],
    "writer (PNG_PARAMS)": PNG_PARAMS,
}


def _png_options(seq: Path) -> dict:
    """Per PNG setting and stream: CPU ms per frame to encode, KiB per frame, and a bit-identical round trip."""
    out = {}
    for stream in ("thermal", "rgb"):
        files = sorted((seq / stream / "data").glob("*.png"))[:100]
        frames = [cv2.imread(str(f), cv2.IMREAD_UNCHANGED) for f in files]
        for name, params in PNG_OPTIONS.items():
            t0 = time.thread_time()
            bufs = [cv2.imencode(".png", im, params)[1] for im in frames]
            ms = 1e3 * (time.thread_time() - t0) / max(len(frames), 1)
            same = all(np.array_equal(cv2.imdecode(b, cv2.IMREAD_UNCHANGED), im) for b, im in zip(bufs, frames))
            out.setdefault(name, {})[stream] = {"ms": round(ms, 3), "kib": round(sum(map(len, bufs)) / 1024 /
                                                max(len(bufs), 1), 2), "lossless": same}
    return out


def run(args: argparse.Namespace) -> dict:
    """One timed simulation; the figures as a dict."""
    rig = paper_rig(args.platform) if args.paper_rig else CameraRigConfig()
    cfg = SimConfig(scenario=args.scenario, platform=args.platform, condition=args.condition, duration_s=args.duration,
                    seed=args.seed, cameras=rig)
    with tempfile.TemporaryDirectory() as tmp, _StageTimer(sim_mod.camera_sensors(cfg)[0].K) as timer:
        out = args.out or Path(tmp) / "seq"
        before = _uptime()
        chains_in = "processes" if sim_mod.chains_in_processes() else "threads"
        t0, c0 = time.perf_counter(), _cpu_s()
        sim_mod.simulate_sequence(cfg, out, progress=False)
        wall, cpu = time.perf_counter() - t0, _cpu_s() - c0
        after = _uptime()
        size = _folder_bytes(out)
        png = _png_options(out) if args.png_options else None
    frames = int(args.duration * rig.thermal_rate_hz) + 1
    tot = timer.totals
    stages = {k: round(v, 3) for k, v in tot.items()}
    stages["other"] = round(cpu - sum(tot.values()), 3)  # scene, motion, IMU, CSV/TUM writing, IPC
    chains = {"thermal": tot["raycast_thermal"] + tot["thermal_render"], "rgb": tot["raycast_rgb"] + tot["rgb_render"]}
    # with the chains in processes on an otherwise idle 2-core machine, the frames take at least the longest chain and
    # half of all per-frame work; the rest ("other") is counted as serial: an estimate, not a measurement
    frames_s = max(*chains.values(), (sum(chains.values()) + tot["png_write"]) / 2)
    return {
        "platform": args.platform, "scenario": args.scenario, "condition": args.condition,
        "thermal_size": f"{rig.width}x{rig.height}", "thermal_rate_hz": rig.thermal_rate_hz,
        "rgb_size": f"{rig.rgb_width or rig.width}x{rig.rgb_height or rig.height}",
        "rgb_rate_hz": rig.thermal_rate_hz / rig.rgb_every, "duration_s": args.duration, "thermal_frames": frames,
        "camera_chains_in": chains_in,
        "wall_s": round(wall, 3), "realtime_factor": round(args.duration / wall, 2), "cpu_s": round(cpu, 3),
        "realtime_factor_cpu": round(args.duration / cpu, 2), "uptime_before": before, "uptime_after": after,
        "load_average_1min": round(os.getloadavg()[0], 2), "ms_per_thermal_frame": round(1000 * wall / frames, 2),
        "disk_bytes": size, "disk_mb_per_min": round(size / 1e6 * 60.0 / args.duration, 2),
        "stages_cpu_s": stages, "chain_cpu_s": {k: round(v, 3) for k, v in chains.items()},
        "idle_2core_wall_estimate_s": round(frames_s + max(stages["other"], 0.0), 3),
        "idle_2core_realtime_factor_estimate": round(args.duration / (frames_s + max(stages["other"], 0.0)), 2),
        "cpu_count": os.cpu_count(), **({"png_options": png} if png else {}),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=60.0, help="sequence length, s")
    ap.add_argument("--platform", choices=["handheld", "robot"], default="handheld")
    ap.add_argument("--scenario", default="corridor")
    ap.add_argument("--condition", default="benign")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--paper-rig", action="store_true", help="paper sizes and rates instead of the compact default")
    ap.add_argument("--out", type=Path, default=None, help="keep the sequence here (default: temporary folder)")
    ap.add_argument("--png-options", action="store_true", help="also time a few lossless PNG settings on the frames")
    ap.add_argument("--baseline", metavar="REV", default=None,
                    help="also run the bench of this git commit (its own code and script) right after, and compare")
    args = ap.parse_args()
    result = run(args)
    if args.baseline:
        argv = [a for a in sys.argv[1:] if a not in ("--baseline", args.baseline) and not a.startswith("--baseline=")]
        base = _baseline(args.baseline, argv)
        result = {"current": result, f"baseline_{args.baseline}": base,
                  "speedup_wall": round(base["wall_s"] / result["wall_s"], 2),
                  "speedup_cpu": round(base["cpu_s"] / result["cpu_s"], 2)}
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
