"""End to end: the demo simulates, runs every default mode with the shipped model, and reports."""
import json

import pytest

from hybrid_tio.app.demo import DemoConfig, run_demo


@pytest.mark.slow
def test_demo_runs_every_mode_and_writes_the_report(tmp_path):
    lines: list[str] = []
    report = run_demo(tmp_path, DemoConfig(duration_s=6.0), log=lines.append)
    assert len(lines) == 2 * (1 + 4)  # progress: simulate + 4 modes per sequence
    for name in ("demo_benign", "demo_smoke"):
        for mode in ("end2end", "graph", "zupt", "vio"):
            rec = json.loads((tmp_path / "runs" / name / mode / "run.json").read_text())
            assert rec["mode"] == mode and rec["status"] in ("ok", "lost"), rec
    md = (tmp_path / "report.md").read_text()
    assert "demo_benign" in md and "demo_smoke" in md and "hybrid-tio graph" in md
    assert (tmp_path / "plots" / "handheld_demo_smoke.png").stat().st_size > 10_000
    cells = {(r["sequence"], r["method"]) for r in report["runs"]}
    assert ("demo_smoke", "ZUPT-INS") in cells
    assert json.loads((tmp_path / "report.json").read_text())["demo"]["wall_s"] > 0
