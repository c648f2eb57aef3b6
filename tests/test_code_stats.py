"""benchmarks/code_stats.py on a tiny synthetic checkout: every figure it prints is a known answer."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

SOURCE = '''"""A module."""


def documented(x: int, *, y: float = 1.0) -> float:
    """Has a docstring and full hints."""
    return x * y


def untyped(x):
    return x


class Thing:
    def method(self, a: int) -> int:
        """Self needs no hint."""
        def inner(b):
            return b
        return inner(a)

    def _private(self, a):
        return a
'''


def test_counts_lengths_docstrings_hints_and_long_lines(tmp_path):
    pkg = tmp_path / "factors"
    pkg.mkdir()
    (pkg / "a.py").write_text(SOURCE + "LONG = '" + "x" * 130 + "'\n")
    long_body = "\n".join(f"    v{i} = {i}" for i in range(70))
    (pkg / "b.py").write_text(f"def long_one() -> None:\n{long_body}\n")
    script = ROOT / "benchmarks" / "code_stats.py"
    proc = subprocess.run([sys.executable, str(script), "--json", "--root", str(tmp_path)],
                          capture_output=True, text=True, check=True)
    stats = json.loads(proc.stdout)
    # documented (3 lines), untyped (2), method (5), inner (2), _private (2), long_one (71)
    assert stats["n_functions"] == 6 and stats["n_public_functions"] == 5
    assert stats["median_function_lines"] == 2.5
    assert stats["n_functions_over_60_lines"] == 1 and stats["n_functions_over_80_lines"] == 0
    assert stats["factors_functions_over_60_lines"] == ["factors/b.py::long_one (71)"]
    assert stats["pct_public_without_docstring"] == 60.0  # untyped, inner, long_one
    assert stats["pct_public_incomplete_type_hints"] == 40.0  # untyped, inner
    n_lines = len((SOURCE + "LONG\n").splitlines()) + 71
    assert stats["n_source_lines"] == n_lines
    assert stats["pct_lines_over_120_chars"] == round(100 / n_lines, 1)
