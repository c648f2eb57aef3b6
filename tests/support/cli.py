"""Run the command-line interface in-process and capture what a user would see."""
from __future__ import annotations

import sys

import pytest

from hybrid_tio.app.cli import main


def run_cli(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """Run ``hybrid_tio.app.cli:main`` with ``args``; returns (exit code, stdout, stderr).

    Asserts the CLI's promise that no traceback ever reaches the user.
    """
    old = sys.argv
    sys.argv = ["hybrid-tio", *args]
    try:
        main()
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    finally:
        sys.argv = old
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return code, out, err
