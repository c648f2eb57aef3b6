"""``hybrid-tio demo``: the main job on built-in defaults.

1. Simulate a short benign and a short smoke hand-held sequence (both with a foot IMU).
2. Run end2end, graph, zupt and vio on each (the learned modes use the shipped model).
3. Evaluate them against ground truth and write ``OUT/report.md`` with tables and plots.

A mode that fails is recorded as failed (its ``run.json`` says why) and the demo goes on.
"""
from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

from hybrid_tio.app.runner import RunOptions, run
from hybrid_tio.core import atomic
from hybrid_tio.core.config_tree import to_dict
from hybrid_tio.sim.config import SimConfig


@dataclass
class DemoConfig:
    """What the demo simulates and runs."""

    duration_s: float = 40.0
    """Length of each simulated sequence, s."""
    seed: int = 7
    """Seed of both simulated sequences."""
    modes: tuple[str, ...] = ("end2end", "graph", "zupt", "vio")
    """Estimators run on each sequence."""
    sequences: dict[str, SimConfig] = field(default_factory=lambda: {
        "demo_benign": SimConfig(scenario="corridor", platform="handheld", condition="benign"),
        "demo_smoke": SimConfig(scenario="firefighter", platform="handheld", condition="smoke"),
    })
    """Simulator configs by sequence name (duration and seed are set from the fields above)."""


def run_demo(out: str | Path, cfg: DemoConfig | None = None, log: Callable[[str], None] = print) -> dict:
    """Run the demo into ``out``; returns the report dict (also in ``OUT/report.json``)."""
    from hybrid_tio.eval.report import build_report
    from hybrid_tio.sim.simulate import simulate_sequence

    cfg = cfg or DemoConfig()
    out = Path(out)
    t0 = time.perf_counter()
    steps = len(cfg.sequences) * (1 + len(cfg.modes))
    step = 0
    timings: dict[str, float] = {}
    for name, sim in cfg.sequences.items():
        step += 1
        seq_dir = out / "sequences" / name
        log(f"[{step}/{steps}] simulate {name} ({sim.scenario}, {sim.condition}, {cfg.duration_s:.0f} s)")
        ts = time.perf_counter()
        simulate_sequence(replace(sim, duration_s=cfg.duration_s, seed=cfg.seed, name=name), seq_dir, progress=False)
        timings[f"simulate/{name}"] = time.perf_counter() - ts
        for mode in cfg.modes:
            step += 1
            ts = time.perf_counter()
            try:
                rec = run(mode, seq_dir, out / "runs" / name / mode, RunOptions())
                status = rec["status"]
            except Exception as exc:  # recorded in run.json by the runner; the demo goes on
                status = f"failed ({exc})"
            timings[f"{mode}/{name}"] = time.perf_counter() - ts
            log(f"[{step}/{steps}] {mode:8s} on {name}: {status} ({timings[f'{mode}/{name}']:.1f} s)")
    report = build_report(out / "runs", out)
    report["demo"] = {"config": to_dict(cfg), "wall_s": time.perf_counter() - t0, "timings_s": timings}
    atomic.write_text(out / "report.json", json.dumps(report, indent=2, default=str))
    return report
