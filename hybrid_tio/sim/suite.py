"""Suites of simulated sequences with train/validation/test splits and a manifest.

``paper``: the DeepTIO paper's dataset shape with fixed seeds.
  * hand-held: 19 sequences in 5 buildings (library, office, apartment, underground storage, firefighter
    training facility); test = Corridor 1, Corridor 2, Large Office*, Library 1*, Library 2*
    (* misaligned: IMU clock offset 1-2 s) and the smoke-filled firefighter sequence; 2 of the
    13 training sequences are held out for validation.
  * robot: 30 sequences in 3 buildings (CPS lab, department corridors, office block); test =
    CPS Lab 1-4 (benign, benign, poor, dark; VICON-like ground truth) and Corridors 1-3; 3 of the 23
    training sequences are held out for validation.
``paper-plus``: ``paper`` unchanged (the same seeds, splits and durations), plus 12 more hand-held training walks
  (two per training building's scenario, the firefighter pair one benign and one in smoke, three misaligned), so that
  a model can be trained on more hand-held data against the same validation and test sequences.
``smoke-mini``: 2 hand-held + 2 robot sequences of a few seconds for CI and tests.

``plan_suite(name, ...)`` returns the entries without simulating anything; ``run_suite`` simulates them
in parallel processes or Ray tasks, skipping finished sequences (a folder with ``sequence.yaml``) and redoing
half-written ones, and writes ``DIR/manifest.yaml``.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import yaml

from hybrid_tio.core import atomic
from hybrid_tio.core.config_tree import config_hash, to_dict
from hybrid_tio.sim.config import CameraRigConfig, SimConfig
from hybrid_tio.sim.simulate import simulate_sequence

if TYPE_CHECKING:
    from hybrid_tio.app.executor import Executor

SUITES = ("paper", "paper-plus", "smoke-mini")
"""Suite names accepted by ``plan_suite``."""
SPLITS = ("train", "validation", "test")
"""Split names, in manifest order."""
SUITE_SEED = 20190412
"""Base seed of the suites (each sequence gets ``SUITE_SEED + its index``)."""


@dataclass
class SuiteEntry:
    """One planned sequence of a suite."""

    name: str
    """Folder name under the suite directory."""
    split: str
    """``train``, ``validation`` or ``test``."""
    building: str
    """Building it was recorded in (several scenarios may share one building)."""
    mirrors: str | None
    """The paper's sequence this one stands for (test sequences), else None."""
    config: SimConfig
    """Full simulator config."""


# (name, split, building, scenario, condition, misaligned, mirrors)
_HANDHELD = [
    ("hh_corridor_1", "test", "office", "corridor", "benign", False, "Corridor 1"),
    ("hh_corridor_2", "test", "office", "corridor", "benign", False, "Corridor 2"),
    ("hh_large_office", "test", "office", "office", "benign", True, "Large Office*"),
    ("hh_library_1", "test", "library", "library", "benign", True, "Library 1*"),
    ("hh_library_2", "test", "library", "library", "benign", True, "Library 2*"),
    ("hh_firefighter_smoke", "test", "firefighter", "firefighter", "smoke", False, "Firefighter facility (smoke)"),
    ("hh_library_3", "train", "library", "library", "benign", False, None),
    ("hh_library_4", "train", "library", "library", "benign", True, None),
    ("hh_library_5", "validation", "library", "library", "benign", False, None),
    ("hh_office_1", "train", "office", "office", "benign", False, None),
    ("hh_office_2", "train", "office", "office", "benign", True, None),
    ("hh_corridor_3", "train", "office", "corridor", "benign", False, None),
    ("hh_corridor_4", "validation", "office", "corridor", "benign", False, None),
    ("hh_apartment_1", "train", "apartment", "apartment", "benign", False, None),
    ("hh_apartment_2", "train", "apartment", "apartment", "benign", False, None),
    ("hh_apartment_3", "train", "apartment", "apartment", "benign", True, None),
    ("hh_storage_1", "train", "storage", "storage", "benign", False, None),
    ("hh_storage_2", "train", "storage", "storage", "benign", False, None),
    ("hh_firefighter_1", "train", "firefighter", "firefighter", "benign", False, None),
]
_ROBOT_TEST = [
    ("rb_cps_lab_1", "cps_lab", "lab", "benign", "CPS Lab 1"),
    ("rb_cps_lab_2", "cps_lab", "lab", "benign", "CPS Lab 2"),
    ("rb_cps_lab_3", "cps_lab", "lab", "poor", "CPS Lab 3 (poor light)"),
    ("rb_cps_lab_4", "cps_lab", "lab", "dark", "CPS Lab 4 (dark)"),
    ("rb_corridor_1", "corridors", "corridor", "benign", "Corridor 1"),
    ("rb_corridor_2", "corridors", "corridor", "benign", "Corridor 2"),
    ("rb_corridor_3", "corridors", "corridor", "benign", "Corridor 3"),
]
# 23 robot training/validation sequences: (building, scenario, conditions cycled)
_ROBOT_TRAIN = [("cps_lab", "lab", ("benign", "poor", "dark"), 9), ("corridors", "corridor", ("benign",), 8),
                ("office_block", "office", ("benign", "poor"), 6)]


# extra hand-held training walks of ``paper-plus``: (scenario, building, condition, misaligned), two per scenario
_HANDHELD_EXTRA = [
    ("library", "library", "benign", True), ("library", "library", "benign", False),
    ("office", "office", "benign", False), ("office", "office", "benign", True),
    ("corridor", "office", "benign", False), ("corridor", "office", "benign", False),
    ("apartment", "apartment", "benign", False), ("apartment", "apartment", "benign", True),
    ("storage", "storage", "benign", False), ("storage", "storage", "benign", False),
    ("firefighter", "firefighter", "benign", False), ("firefighter", "firefighter", "smoke", False),
]
EXTRA_SEED = SUITE_SEED + 1000
"""Base seed of ``paper-plus``'s extra walks (and of their durations and offsets), apart from every ``paper`` seed."""


def _extra_entries(rigs: dict[str, CameraRigConfig], duration_scale: float) -> list[SuiteEntry]:
    rows, count = [], {}
    for scenario, building, condition, misaligned in _HANDHELD_EXTRA:
        count[scenario] = count.get(scenario, 0) + 1
        rows.append((f"hh_{scenario}_extra_{count[scenario]}", "train", building, scenario, condition, misaligned,
                     None, "handheld"))
    return _entries(rows, EXTRA_SEED, rigs, duration_scale)


def _paper_entries(rigs: dict[str, CameraRigConfig], duration_scale: float) -> list[SuiteEntry]:
    rows = [(n, s, b, sc, c, m, mir, "handheld") for n, s, b, sc, c, m, mir in _HANDHELD]
    rows += [(n, "test", b, sc, c, False, mir, "robot") for n, b, sc, c, mir in _ROBOT_TEST]
    for building, scenario, conditions, count in _ROBOT_TRAIN:
        for i in range(count):
            split = "validation" if i == count - 1 else "train"
            condition = conditions[i % len(conditions)]
            rows.append((f"rb_{scenario}_train_{i + 1}", split, building, scenario, condition, False, None, "robot"))
    return _entries(rows, SUITE_SEED, rigs, duration_scale)


def _entries(rows: list[tuple], base_seed: int, rigs: dict[str, CameraRigConfig],
             duration_scale: float) -> list[SuiteEntry]:
    """Entries of ``rows`` (name, split, building, scenario, condition, misaligned, mirrors, platform): row i gets
    seed ``base_seed + i``; durations (60-120 s) and offsets of misaligned rows (1-2 s) are drawn in row order from
    a generator seeded with ``base_seed``."""
    rng = np.random.default_rng(base_seed)
    entries = []
    for idx, (name, split, building, scenario, condition, misaligned, mirrors, platform) in enumerate(rows):
        duration = float(np.round(rng.uniform(60.0, 120.0), 1))
        offset = float(np.round(rng.uniform(1.0, 2.0), 2)) if misaligned else 0.0
        cfg = SimConfig(scenario=scenario, platform=platform, condition=condition, duration_s=duration * duration_scale,
                        seed=base_seed + idx, name=name, time_offset_imu_s=offset, cameras=rigs[platform])
        entries.append(SuiteEntry(name, split, building, mirrors, cfg))
    return entries


def _mini_entries(rigs: dict[str, CameraRigConfig], duration_scale: float) -> list[SuiteEntry]:
    rows = [("mini_hh_corridor", "train", "office", "corridor", "handheld", "benign", 0.0),
            ("mini_hh_smoke", "test", "firefighter", "firefighter", "handheld", "smoke", 1.5),
            ("mini_rb_lab", "validation", "cps_lab", "lab", "robot", "dark", 0.0),
            ("mini_rb_corridor", "test", "corridors", "corridor", "robot", "benign", 0.0)]
    return [SuiteEntry(n, s, b, None, SimConfig(scenario=sc, platform=p, condition=c,
                                                duration_s=4.0 * duration_scale, seed=SUITE_SEED + 100 + i,
                                                name=n, time_offset_imu_s=o, cameras=rigs[p]))
            for i, (n, s, b, sc, p, c, o) in enumerate(rows)]


def plan_suite(name: str, rig: CameraRigConfig | dict[str, CameraRigConfig] | None = None,
               duration_scale: float = 1.0) -> list[SuiteEntry]:
    """The entries of suite ``name`` (see module doc) with durations scaled by ``duration_scale``.

    ``rig``: one camera rig for all, or one per platform (``{"handheld": ..., "robot": ...}``); None = compact.
    """
    if name not in SUITES:
        raise ValueError(f"unknown suite {name!r}; choose from {SUITES}")
    if duration_scale <= 0:
        raise ValueError("duration_scale must be positive")
    rigs = rig if isinstance(rig, dict) else {"handheld": rig or CameraRigConfig(), "robot": rig or CameraRigConfig()}
    if name == "smoke-mini":
        return _mini_entries(rigs, duration_scale)
    extra = _extra_entries(rigs, duration_scale) if name == "paper-plus" else []
    return _paper_entries(rigs, duration_scale) + extra


def manifest(suite: str, entries: list[SuiteEntry]) -> dict:
    """The ``manifest.yaml`` content: per-sequence facts and the split lists."""
    seqs = [{"name": e.name, "path": e.name, "split": e.split, "platform": e.config.platform, "building": e.building,
             "scenario": e.config.scenario, "condition": e.config.condition, "duration_s": e.config.duration_s,
             "seed": e.config.seed, "time_offset_imu_s": e.config.time_offset_imu_s, "mirrors": e.mirrors,
             "config_hash": config_hash(e.config)} for e in entries]
    rigs = {e.config.platform: to_dict(e.config.cameras) for e in entries}
    splits = {s: [e.name for e in entries if e.split == s] for s in SPLITS}
    return {"suite": suite, "cameras": rigs, "sequences": seqs, "splits": splits}


def _simulate_one(args: tuple[SimConfig, str]) -> str:
    cfg, out = args
    simulate_sequence(cfg, out, progress=False)
    return cfg.sequence_name()


def run_suite(suite: str, out: str | Path, *, rig: CameraRigConfig | dict[str, CameraRigConfig] | None = None,
              duration_scale: float = 1.0, workers: int | None = None, progress: bool | None = None,
              executor: Executor | None = None) -> Path:
    """Simulate suite ``suite`` into ``out`` (one folder per sequence) and write ``out/manifest.yaml``.

    Finished sequences (their ``sequence.yaml`` exists) are skipped; the rest run on ``executor`` (an
    entered ``hybrid_tio.app.executor`` executor; default: ``workers`` local processes, default all
    cores). A failed sequence is reported by name after the others have finished, and no manifest is
    written then. Returns the manifest path.
    """
    from hybrid_tio.app.executor import LocalExecutor, run_tasks

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    entries = plan_suite(suite, rig, duration_scale)
    todo = [(e.name, (e.config, str(out / e.name))) for e in entries if not (out / e.name / "sequence.yaml").is_file()]
    executor = executor or LocalExecutor(workers or os.cpu_count() or 1)
    run_tasks(executor, _simulate_one, todo, what=f"suite {suite} sequences", progress=progress)
    path = out / "manifest.yaml"
    atomic.write_text(path, yaml.safe_dump(manifest(suite, entries), sort_keys=False))
    return path


__all__ = ["SPLITS", "SUITES", "SuiteEntry", "manifest", "plan_suite", "run_suite"]
