"""Cheap reruns for studies: a run is reused when its cache key (study config, code revision, inputs)
matches the key stored beside its ``run.json``; anything else reruns it through the runner."""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

from hybrid_tio.app.runner import RunOptions, run
from hybrid_tio.core import atomic
from hybrid_tio.core.config_tree import config_hash, to_dict

CACHE_FILE = "cache_key.txt"
"""Written beside ``run.json`` after a successful run; holds the key that produced it."""

_PACKAGE_ROOTS = ("hybrid_tio", "learned", "factors", "eval")


def source_revision(roots: tuple[str, ...]) -> str:
    """Hash of every ``*.py`` below the given folders of the repository (names and bytes), committed or not."""
    import hybrid_tio

    repo = Path(hybrid_tio.__file__).resolve().parent.parent
    h = hashlib.sha256()
    for root in roots:
        for p in sorted((repo / root).rglob("*.py")):
            h.update(str(p.relative_to(repo)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()[:16]


def code_revision() -> str:
    """Hash of the source of every installed package (``hybrid_tio``, ``learned``, ``factors``,
    ``eval``): it changes with any code edit, committed or not."""
    return source_revision(_PACKAGE_ROOTS)


def content_hash(path: str | Path | None) -> str:
    """Hash of a file's bytes, or of every file below a folder (names and bytes); "none" for None
    or a path that does not exist."""
    if path is None or not Path(path).exists():
        return "none"
    path = Path(path)
    h = hashlib.sha256()
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    for p in files:
        h.update(str(p.relative_to(path) if p != path else p.name).encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def run_key(mode: str, sequence: Path, options: RunOptions, *extra: str) -> str:
    """Cache key of one run: mode, options, the model's and the measurements' contents, the
    sequence's ``sequence.yaml``, ground truth and stream indexes, the code revision and ``extra``
    (image files themselves are not hashed: a sequence rewritten in place must change its yaml)."""
    seq = Path(sequence)
    parts = [mode, json.dumps(to_dict(options), sort_keys=True, default=str), content_hash(options.model),
             content_hash(options.measurements), content_hash(seq / "sequence.yaml"),
             content_hash(seq / "groundtruth.tum"), content_hash(seq / "imu" / "data.csv"),
             content_hash(seq / "thermal" / "data.csv"), code_revision(), *extra]
    return config_hash({}, *parts)


def cached_run(mode: str, sequence: Path, out: Path, options: RunOptions, *extra: str) -> tuple[dict, bool]:
    """``runner.run`` unless ``out`` already holds a run with the same key. Returns
    ``(run.json record, reused)``. A failed run is recorded by the runner and re-raised."""
    out = Path(out)
    key = run_key(mode, sequence, options, *extra)
    marker = out / CACHE_FILE
    if marker.is_file() and marker.read_text().strip() == key and (out / "run.json").is_file():
        return json.loads((out / "run.json").read_text()), True
    if marker.exists():
        marker.unlink()
    record = run(mode, sequence, out, options)
    atomic.write_text(marker, key + "\n")
    return record, False
