"""``hybrid-tio``: the one console script. Each subcommand lives in ``hybrid_tio/app/commands/`` and is
a thin wrapper that parses options and calls a library function that tests can call directly."""
from __future__ import annotations

import importlib
import os
import sys

# Small numpy matrix products are slower with threaded BLAS, and much slower on a loaded machine;
# torch keeps its own thread pool. Set before numpy is first imported.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import click

from hybrid_tio import __version__
from hybrid_tio.core.errors import ConfigError, DataError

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
}
"""Subcommand -> ``module:click object``; modules load lazily so ``--help`` is fast."""


class LazyGroup(click.Group):
    """A click group that imports each subcommand's module only when it is used."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(n for n in COMMANDS if self._load(n) is not None)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        return self._load(name)

    @staticmethod
    def _load(name: str) -> click.Command | None:
        if name not in COMMANDS:
            return None
        module, attr = COMMANDS[name].split(":")
        try:
            return getattr(importlib.import_module(module), attr)
        except ModuleNotFoundError as exc:
            if exc.name == module:  # that subcommand is not built yet
                return None
            raise


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(__version__, prog_name="hybrid-tio")
def cli() -> None:
    """Thermal-inertial odometry: DeepTIO with learned covariances, fused in a GTSAM factor graph."""


def main() -> None:
    """Entry point: bad input becomes a one-line message and exit code 2, never a traceback."""
    try:
        rc = cli.main(standalone_mode=False)
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        sys.exit(130)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except (DataError, ConfigError, FileNotFoundError) as exc:
        click.echo(f"error: {exc}", err=True)
        sys.exit(2)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    sys.exit(rc if isinstance(rc, int) else 0)


if __name__ == "__main__":
    main()
