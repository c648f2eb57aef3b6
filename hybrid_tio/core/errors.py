"""Errors that name the offending file and line or timestamp."""
from __future__ import annotations

from pathlib import Path


class DataError(ValueError):
    """Bad input data. The message always names the file, and the line or timestamp when known."""

    def __init__(self, path: str | Path, message: str, *, line: int | None = None, t_ns: int | None = None):
        self.path = Path(path)
        self.line = line
        self.t_ns = t_ns
        where = str(path)
        if line is not None:
            where += f":{line}"
        if t_ns is not None:
            where += f" (t={t_ns} ns)"
        super().__init__(f"{where}: {message}")


class ConfigError(ValueError):
    """An invalid configuration value or file."""
