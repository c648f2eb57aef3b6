"""Run independent named tasks (one per sequence, or per sequence and mode) in this process, in local
worker processes, or on a Ray cluster, and yield each result as its task completes.

A task is ``(name, argument)``; the function is module-level (picklable) and its outputs depend only on
its argument (seeds fix everything), so every executor writes the same files. A task that raises is
reported by name, with the exception, while the other tasks go on. Ray is an optional extra
(``pip install -e .[cluster]``); ``--ray-address`` joins a running cluster (``auto``, or
``HOST:PORT``), and without it a local Ray instance is started for the run and stopped after it.
"""
from __future__ import annotations

import multiprocessing as mp
import os
import traceback
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import click
from tqdm import tqdm

from hybrid_tio.core.errors import ConfigError, HybridTioError

EXECUTORS = ("local", "ray")
"""Executor kinds accepted by ``make_executor`` and the ``--executor`` option."""


@dataclass(frozen=True)
class TaskResult:
    """The outcome of one task: its ``value``, or the ``error`` (``Type: message``) and traceback."""

    name: str
    value: Any = None
    error: str | None = None
    traceback: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


class TasksFailed(HybridTioError):
    """Some tasks raised; the message names each one and its error (the other tasks' results stand)."""

    def __init__(self, what: str, failed: list[TaskResult]):
        self.failed = failed
        super().__init__(f"{len(failed)} {what} failed: " + "; ".join(f"{r.name}: {r.error}" for r in failed))


def _call(fn: Callable[[Any], Any], name: str, arg: Any) -> TaskResult:
    try:
        return TaskResult(name, fn(arg))
    except Exception as exc:  # reported by task name; the executor goes on with the others
        return TaskResult(name, error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc())


def _call_packed(job: tuple[Callable[[Any], Any], str, Any]) -> TaskResult:
    return _call(*job)


class LocalExecutor:
    """This process (``workers`` = 1) or a pool of ``workers`` spawned processes."""

    def __init__(self, workers: int = 1):
        self.workers = max(1, workers)

    def __enter__(self) -> LocalExecutor:
        return self

    def __exit__(self, *exc) -> None:
        return None

    def map(self, fn: Callable[[Any], Any], tasks: Iterable[tuple[str, Any]]) -> Iterator[TaskResult]:
        jobs = [(fn, name, arg) for name, arg in tasks]
        if self.workers == 1 or len(jobs) <= 1:
            yield from (_call_packed(job) for job in jobs)
            return
        with mp.get_context("spawn").Pool(min(self.workers, len(jobs))) as pool:
            yield from pool.imap_unordered(_call_packed, jobs)


class RayExecutor:
    """Ray tasks of one CPU each, on the cluster at ``address`` or on a local instance of ``num_cpus``."""

    def __init__(self, address: str | None = None, num_cpus: int | None = None):
        try:
            import ray
        except ImportError:
            raise ConfigError("--executor ray needs Ray: pip install -e .[cluster]") from None
        self._ray = ray
        self.address, self.num_cpus = address, num_cpus
        self._started = False

    def __enter__(self) -> RayExecutor:
        ray = self._ray
        if not ray.is_initialized():
            local = {"num_cpus": self.num_cpus, "include_dashboard": False} if self.address is None else {}
            ray.init(address=self.address, logging_level="ERROR", log_to_driver=False, **local)
            self._started = True
        return self

    def __exit__(self, *exc) -> None:
        if self._started:
            self._ray.shutdown()
            self._started = False

    def map(self, fn: Callable[[Any], Any], tasks: Iterable[tuple[str, Any]]) -> Iterator[TaskResult]:
        ray = self._ray
        remote = ray.remote(num_cpus=1, max_retries=0)(_call)
        pending = {remote.remote(fn, name, arg): name for name, arg in tasks}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            name = pending.pop(ready[0])
            try:
                yield ray.get(ready[0])
            except Exception as exc:  # the worker died (out of memory, killed): the task failed, not the run
                yield TaskResult(name, error=f"{type(exc).__name__}: {exc}")


Executor = LocalExecutor | RayExecutor
"""What ``make_executor`` returns: a context manager with ``map(fn, tasks) -> iterator of TaskResult``."""


def make_executor(kind: str = "local", workers: int | None = None, ray_address: str | None = None) -> Executor:
    """``local``: ``workers`` processes (1: in this process). ``ray``: the cluster at ``ray_address``, else
    a local Ray instance with ``workers`` CPUs. ``workers`` defaults to all cores."""
    if kind == "local":
        if ray_address is not None:
            raise ConfigError("--ray-address needs --executor ray")
        return LocalExecutor(workers or os.cpu_count() or 1)
    if kind == "ray":
        return RayExecutor(ray_address, workers)
    raise ConfigError(f"unknown executor {kind!r}; choose from {EXECUTORS}")


def run_tasks(executor: Executor, fn: Callable[[Any], Any], tasks: list[tuple[str, Any]], *, what: str = "tasks",
              progress: bool | None = None, on_result: Callable[[TaskResult], None] | None = None) -> dict[str, Any]:
    """Run ``tasks`` on an entered ``executor`` with a progress bar (tasks completed / total); returns
    ``{name: value}`` in task order, or raises :class:`TasksFailed` naming every failed task after all
    have run. ``on_result`` sees each result as it arrives."""
    results: dict[str, TaskResult] = {}
    with tqdm(total=len(tasks), desc=what, unit="task", disable=None if progress is None else not progress) as bar:
        for res in executor.map(fn, tasks):
            results[res.name] = res
            if on_result is not None:
                on_result(res)
            bar.set_postfix_str(f"{res.name} {'ok' if res.ok else 'FAILED'}")
            bar.update()
    failed = [results[name] for name, _ in tasks if not results[name].ok]
    if failed:
        raise TasksFailed(what, failed)
    return {name: results[name].value for name, _ in tasks}


def executor_options(command: Callable) -> Callable:
    """Click options ``--executor``, ``--ray-address`` for a command that runs per-sequence tasks."""
    command = click.option("--ray-address", default=None, metavar="ADDRESS",
                           help="Ray cluster to join ('auto' or HOST:PORT); default: start a local instance.")(command)
    return click.option("--executor", "executor_kind", type=click.Choice(EXECUTORS), default="local",
                        show_default=True,
                        help="Run per-sequence tasks in local processes or on Ray (pip install -e .[cluster])")(command)
