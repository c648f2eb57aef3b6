"""``hybrid-tio``: the one console script. Each subcommand lives in ``hybrid_tio/app/commands/`` and is
a thin wrapper that parses options and calls a library function that tests can call directly.

Error contract: the project's own errors (``HybridTioError``: bad data, bad config, an estimate that
cannot be made) and OS errors on the user's files become one line on stderr and exit code 2, never a
traceback. Anything else is a bug and keeps its traceback.
"""
from __future__ import annotations

import importlib
import os
import sys

# Small numpy matrix products are slower with threaded BLAS, and much slower on a loaded machine;
# torch keeps its own thread pool. Set before numpy is first imported.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import click

from hybrid_tio import __version__
from hybrid_tio.core.errors import HybridTioError

COMMANDS: dict[str, str] = {
    "simulate": "hybrid_tio.app.commands.simulate:simulate",
    "validate": "hybrid_tio.app.commands.validate:validate",
    "import": "hybrid_tio.app.commands.import_data:import_group",
    "eval": "hybrid_tio.app.commands.evaluate:evaluate",
    "run": "hybrid_tio.app.commands.run:run_cmd",
    "train": "hybrid_tio.app.commands.train:train",
    "model-info": "hybrid_tio.app.commands.model_info:model_info",
    "export": "hybrid_tio.app.commands.export:export_group",
    "bench": "hybrid_tio.app.commands.bench:bench_group",
    "study": "hybrid_tio.app.commands.study:study_group",
    "report": "hybrid_tio.app.commands.report:report",
    "demo": "hybrid_tio.app.commands.demo:demo",
    "calibrate": "hybrid_tio.app.commands.calibrate:calibrate_cmd",
}
"""Subcommand -> ``module:click object``; modules load lazily so ``--help`` is fast."""


class CommandLoadError(click.ClickException):
    """A registered subcommand whose module or click object cannot be loaded (a broken install or a bug)."""


class LazyGroup(click.Group):
    """A click group that imports each subcommand's module only when it is used. A registered command
    that fails to load is an error (``CommandLoadError``), never silently missing."""

    def list_commands(self, ctx: click.Context | None) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context | None, name: str) -> click.Command | None:
        return self._load(name) if name in COMMANDS else None

    @staticmethod
    def _load(name: str) -> click.Command:
        module, attr = COMMANDS[name].split(":")
        try:
            command = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as exc:
            raise CommandLoadError(f"command {name!r} cannot be loaded from {COMMANDS[name]}: "
                                   f"{type(exc).__name__}: {exc}") from exc
        if not isinstance(command, click.Command):
            raise CommandLoadError(f"command {name!r}: {COMMANDS[name]} is a {type(command).__name__}, "
                                   "not a click command")
        return command


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(__version__, prog_name="hybrid-tio")
def cli() -> None:
    """Thermal-inertial odometry: DeepTIO with learned covariances, fused in a GTSAM factor graph."""


def main() -> None:
    """Entry point: the project's errors and OS errors become a one-line message and exit code 2."""
    try:
        rc = cli.main(standalone_mode=False)
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        sys.exit(130)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except (HybridTioError, OSError) as exc:
        click.echo(f"error: {_one_line(exc)}", err=True)
        sys.exit(2)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    sys.exit(rc if isinstance(rc, int) else 0)


def _one_line(exc: BaseException) -> str:
    """The exception's message on one line (GTSAM and OS messages may span several)."""
    return " ".join(str(exc).split()) or type(exc).__name__


if __name__ == "__main__":
    main()
