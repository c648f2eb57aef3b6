"""Run one of the project's module-level functions in a fresh Python interpreter, beside the caller.

For CPU-bound work that holds the GIL (a Python filter loop): in a thread it would share one core with the
caller's own Python, in a child it has a core of its own. The child is ``python -m hybrid_tio.core.child_process``,
a new interpreter (no fork of a process that may hold threads and locks), with the caller's ``sys.path``.

The call and its result travel as pickles over the child's stdin and stdout. Both ends are this module, and the
pipes are private to the two processes: no pickle is read from a file or from anyone else. The child's own prints
go to its stderr. An exception in the child is raised again in the caller (its pickle, or a ``RuntimeError`` with
its traceback when it does not pickle); a child that dies without answering is a ``RuntimeError`` with the end of
its stderr.
"""
from __future__ import annotations

import importlib
import os
import pickle
import subprocess
import sys
import traceback
from collections.abc import Callable
from concurrent.futures import Executor, Future
from typing import Any, TypeVar

T = TypeVar("T")
STDERR_TAIL_CHARS = 2000
"""How much of a failed child's stderr its error quotes."""


def _target(fn: Callable[..., Any]) -> tuple[str, str]:
    """(module, name) of a module-level function of the project, the only kind a child imports."""
    module, name = getattr(fn, "__module__", ""), getattr(fn, "__qualname__", "")
    if not module.startswith("hybrid_tio.") or not name.isidentifier():
        raise ValueError(f"child_process runs module-level functions of hybrid_tio only, not {module}.{name}")
    return module, name


def submit(pool: Executor, fn: Callable[..., T], *args: Any) -> Future[T]:
    """Start ``fn(*args)`` in a child interpreter now. The returned future (a thread of ``pool`` that waits on the
    child) gives its result, or raises its exception. ``fn`` is a module-level function of ``hybrid_tio``; its
    arguments and result must pickle."""
    module, name = _target(fn)
    payload = pickle.dumps((module, name, args), protocol=pickle.HIGHEST_PROTOCOL)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    proc = subprocess.Popen([sys.executable, "-m", __name__], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=env)
    return pool.submit(_answer, proc, payload, f"{module}.{name}")


def _answer(proc: subprocess.Popen, payload: bytes, what: str) -> Any:
    out, err = proc.communicate(payload)
    if proc.returncode != 0 or not out:
        tail = err.decode(errors="replace")[-STDERR_TAIL_CHARS:]
        raise RuntimeError(f"{what} in a child process exited with code {proc.returncode} and no answer:\n{tail}")
    ok, value = pickle.loads(out)
    if ok:
        return value
    raise value


def _outcome(module: str, name: str, args: tuple[Any, ...]) -> bytes:
    """The pickled (True, result) or (False, exception) of the call."""
    try:
        fn = getattr(importlib.import_module(module), name)
        return pickle.dumps((True, fn(*args)), protocol=pickle.HIGHEST_PROTOCOL)
    except Exception as exc:  # every failure goes back to the caller
        try:
            pickle.loads(answer := pickle.dumps((False, exc), protocol=pickle.HIGHEST_PROTOCOL))
            return answer
        except Exception:
            text = "".join(traceback.format_exception(exc))
            return pickle.dumps((False, RuntimeError(f"{module}.{name} failed in a child process:\n{text}")))


def _main() -> None:
    answer_fd = os.dup(1)
    os.dup2(2, 1)  # the function's own prints must not mix with the answer
    module, name, args = pickle.load(sys.stdin.buffer)
    with os.fdopen(answer_fd, "wb") as answer:
        answer.write(_outcome(module, name, args))


if __name__ == "__main__":
    _main()
