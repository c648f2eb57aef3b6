"""Reader of a suite's ``manifest.yaml`` (written by ``hybrid_tio.sim.suite``): train/val/test lists.

Entries are sequence folders relative to the suite folder. A manifest is data, so an entry that is
absolute or climbs out of the suite (``..``) is refused; a suite that gathers sequences from
elsewhere does it with symbolic links inside its folder, which its owner made on purpose.
"""
from __future__ import annotations

from pathlib import Path, PurePosixPath

import yaml

from hybrid_tio.core.errors import DataError

SPLIT_ALIASES = (("train", "train"), ("val", "validation"), ("test", "test"))
"""(split, accepted alternative key) pairs."""


def read_manifest(root: str | Path) -> dict[str, list[Path]]:
    """Split lists of a suite folder: ``manifest.yaml`` with ``train``, ``val`` (or ``validation``) and
    ``test`` lists of sequence names or relative paths (or mappings with a ``path``/``name`` key), at
    the top level or under ``splits``. Returns absolute-or-as-given paths below ``root``."""
    root = Path(root)
    path = root / "manifest.yaml"
    if not path.is_file():
        raise DataError(path, "suite manifest not found (needs train/val/test lists)")
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise DataError(path, f"invalid YAML: {exc}") from None
    if not isinstance(doc, dict):
        raise DataError(path, "top level must be a mapping")
    splits = doc.get("splits", doc)
    out: dict[str, list[Path]] = {}
    for split, alias in SPLIT_ALIASES:
        items = splits.get(split) or splits.get(alias) or []
        paths = []
        for it in items:
            name = it.get("path", it.get("name")) if isinstance(it, dict) else it
            if not isinstance(name, str):
                raise DataError(path, f"entry {it!r} of {split} is not a sequence name")
            rel = PurePosixPath(name)
            if rel.is_absolute() or ".." in rel.parts or Path(name).is_absolute():
                raise DataError(path, f"entry {name!r} of {split} points outside the suite folder")
            paths.append(root / name)
        out[split] = paths
    if not out["train"]:
        raise DataError(path, "the train split is empty")
    return out


def tuning_sequences(root: str | Path, splits: list[str] | None = None) -> list[Path]:
    """The sequences of ``splits`` (default train; ``validation`` means ``val``) of the suite at ``root``, for
    choosing a default. Raises ``ValueError`` for the test split: it is for reporting only."""
    names = [{"validation": "val"}.get(s, s) for s in (splits or ["train"])]
    if "test" in names:
        raise ValueError("defaults are derived on the train and validation splits only, not on test")
    manifest = read_manifest(root)
    return [p for split in names for p in manifest[split]]
