"""The project's errors. The CLI turns any :class:`HybridTioError` into a one-line message and exit code 2.

- :class:`DataError`: bad input data (names the file, and the line or timestamp when known);
- :class:`ConfigError`: an invalid configuration value or file (names the field);
- :class:`EstimationError`: the input is valid but an estimator cannot produce a result from it.
"""
from __future__ import annotations

from pathlib import Path


class HybridTioError(Exception):
    """Base class of the errors the project raises on purpose (never a bare traceback to the user)."""


class DataError(HybridTioError, ValueError):
    """Bad input data. The message always names the file, and the line or timestamp when known."""

    def __init__(self, path: str | Path, message: str, *, line: int | None = None, t_ns: int | None = None):
        self.path = Path(path)
        self.message = message
        self.line = line
        self.t_ns = t_ns
        where = str(path)
        if line is not None:
            where += f":{line}"
        if t_ns is not None:
            where += f" (t={t_ns} ns)"
        super().__init__(f"{where}: {message}")

    def __reduce__(self) -> tuple:
        """Pickles with its fields (``Exception`` would re-create it from the formatted message alone)."""
        return _data_error, (type(self), self.path, self.message, self.line, self.t_ns)


def _data_error(cls: type[DataError], path: Path, message: str, line: int | None, t_ns: int | None) -> DataError:
    return cls(path, message, line=line, t_ns=t_ns)


class ConfigError(HybridTioError, ValueError):
    """An invalid configuration value or file."""


class EstimationError(HybridTioError, RuntimeError):
    """An estimator cannot produce a result from valid input (too little data, a failed re-initialisation)."""
