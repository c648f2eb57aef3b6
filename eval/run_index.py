"""Reading a folder of runs: every ``run.json`` below a root, at any nesting depth, with the files the
runner writes beside it (``trajectory.tum``, ``measurements.csv``, ``covariance.csv``)."""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hybrid_tio.core.covariance_file import read_covariance_csv
from hybrid_tio.core.errors import DataError
from hybrid_tio.core.relpose import RelativePose, read_measurements
from hybrid_tio.core.trajectory import Trajectory, read_tum

MODE_METHODS: dict[str, str] = {
    "vio": "VIO",
    "vinet": "VINet",
    "end2end": "DeepTIO",
    "graph": "hybrid-tio graph",
    "zupt": "ZUPT-INS",
    "imu": "IMU only",
    "wheel": "Inertial+Wheel",
}
"""Run mode -> method name in tables; a run.json ``label`` overrides it (e.g. "Vanilla DeepTIO")."""
END2END_VARIANTS: dict[str, str] = {"all_sf": "DeepTIO", "imu_thermal_sf": "Vanilla DeepTIO"}
"""end2end model variant (run.json ``variant``) -> method name; other variants read "DeepTIO (<variant>)"."""

"""``covariance.csv``: t_s, 36 pose-covariance entries (row-major, GTSAM order), 9 velocity entries."""


@dataclass
class RunRecord:
    """One run folder and its ``run.json``.

    Attributes:
        folder: the folder holding ``run.json``.
        record: the parsed ``run.json``.
        sequence_path: the sequence folder, resolved (None when it cannot be found).
    """

    folder: Path
    record: dict
    sequence_path: Path | None

    @property
    def mode(self) -> str:
        return str(self.record["mode"])

    @property
    def method(self) -> str:
        """Table column name: ``label`` if set; end2end by its model ``variant`` (Vanilla DeepTIO is the
        variant without hallucination); a graph fed by the oracle is marked so; else by mode."""
        if self.record.get("label"):
            return str(self.record["label"])
        variant = self.record.get("variant")
        if self.mode == "end2end" and variant:
            return END2END_VARIANTS.get(str(variant), f"DeepTIO ({variant})")
        if self.mode == "graph" and str(self.record.get("model") or "").startswith("oracle:"):
            return "hybrid-tio graph (oracle)"
        return MODE_METHODS.get(self.mode, self.mode)

    @property
    def status(self) -> str:
        return str(self.record.get("status", "ok"))

    @property
    def lost_intervals_s(self) -> list[tuple[float, float]]:
        return [(float(a), float(b)) for a, b in self.record.get("lost_intervals_s", []) or []]

    @property
    def was_lost(self) -> bool:
        """True when the estimator reported itself lost for part of the run."""
        return self.status == "lost" or bool(self.lost_intervals_s)

    def trajectory(self) -> Trajectory:
        """The run's ``trajectory.tum`` (``DataError`` if missing or malformed)."""
        return read_tum(self.folder / "trajectory.tum")

    def measurements(self) -> tuple[list[RelativePose], list[str]]:
        """The run's ``measurements.csv`` and the skipped-row messages."""
        return read_measurements(self.folder / "measurements.csv")

    def covariances(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The run's ``covariance.csv``, see ``read_covariance_csv``."""
        return read_covariance_csv(self.folder / "covariance.csv")


def _resolve_sequence(raw: str, folder: Path, root: Path) -> Path | None:
    """``run.json``'s sequence path as written (absolute or relative to the working directory), else
    relative to the run folder or to the runs root: the first that holds a ``sequence.yaml``."""
    p = Path(raw)
    candidates = [p] if p.is_absolute() else [p, folder / p, root / p]
    for c in candidates:
        if (c / "sequence.yaml").is_file():
            return c.resolve()
    return None


def load_run(run_json: Path, root: Path | None = None) -> RunRecord:
    """Parse one ``run.json``; ``DataError`` naming the file (and line) when it is malformed."""
    run_json = Path(run_json)
    try:
        record = json.loads(run_json.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise DataError(run_json, f"invalid JSON: {exc.msg}", line=exc.lineno) from None
    if not isinstance(record, dict):
        raise DataError(run_json, "top level must be a JSON object")
    for key in ("mode", "sequence"):
        if key not in record:
            raise DataError(run_json, f"missing key {key!r}")
    folder = run_json.parent
    return RunRecord(folder, record, _resolve_sequence(str(record["sequence"]), folder, Path(root or folder)))


def find_runs(root: str | Path) -> list[RunRecord]:
    """All runs below ``root`` (any nesting), sorted by folder. ``DataError`` when there are none."""
    root = Path(root)
    if not root.is_dir():
        raise DataError(root, "runs folder not found")
    runs = [load_run(p, root) for p in sorted(root.rglob("run.json"))]
    if not runs:
        raise DataError(root, "no run.json found below this folder")
    return runs


def find_sequence_dirs(root: str | Path) -> list[Path]:
    """Sequence folders (holding ``sequence.yaml``) below ``root``, following symbolic links, sorted."""
    root = Path(root)
    found = [Path(d) for d, _, files in os.walk(root, followlinks=True) if "sequence.yaml" in files]
    return sorted(found)


