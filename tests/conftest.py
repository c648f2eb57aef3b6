"""Shared fixtures; the helpers behind them live in ``tests/support``."""
from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from tests.support.sequences import write_tiny_sequence


def _share_cores_between_workers() -> None:
    """Under pytest-xdist every worker gets its share of the cores for torch's thread pool: two workers each
    spinning two OpenMP threads on two cores slow each other down. Set before any test module imports torch,
    which reads it then; a thread count the caller already set is kept."""
    workers = os.environ.get("PYTEST_XDIST_WORKER_COUNT")
    if workers:
        os.environ.setdefault("OMP_NUM_THREADS", str(max(1, (os.cpu_count() or 1) // int(workers))))


_share_cores_between_workers()

RNG_SEED = 20240607
"""Seed of the ``rng`` fixture: every test that asks for it gets a fresh generator in the same state."""


@pytest.fixture
def rng() -> np.random.Generator:
    """A NumPy generator of the test's own, so no test's random draws depend on which tests ran before."""
    return np.random.default_rng(RNG_SEED)


@pytest.fixture(autouse=True)
def _own_global_rng_state() -> Iterator[None]:
    """NumPy's legacy global generator and torch's CPU generator are restored after every test, so a test that
    seeds or draws from them (``torch.manual_seed``, weight initialisation) leaves the next test's draws alone.
    Torch is forked only once some module has imported it: the fixture never imports torch itself."""
    np_state = np.random.get_state()
    torch = sys.modules.get("torch")
    try:
        if torch is None:
            yield
        else:
            with torch.random.fork_rng(devices=[]):
                yield
    finally:
        np.random.set_state(np_state)


class RayInstance:
    """The local Ray instance (2 CPUs) that the tests share: started on first use and restarted only when a
    test asks for another runtime environment, so its workers, once they have imported torch and gtsam, serve
    the later tests too. Executors join it and leave it running."""

    def __init__(self) -> None:
        import ray  # the [cluster] extra, part of the test extras: a missing one fails, it does not skip

        self.ray = ray
        self._env: dict | None = None

    def __call__(self, runtime_env: dict | None = None):
        """The ``ray`` module, initialised with ``runtime_env`` (None: Ray's default)."""
        if self.ray.is_initialized() and self._env != runtime_env:
            self.ray.shutdown()
        if not self.ray.is_initialized():
            self.ray.init(num_cpus=2, include_dashboard=False, logging_level="ERROR", log_to_driver=False,
                          runtime_env=runtime_env)
            self._env = runtime_env
        return self.ray


@pytest.fixture(scope="session")
def ray_local() -> Iterator[RayInstance]:
    """The shared ``RayInstance``: call it for the ``ray`` module. Every test that uses it runs in one xdist
    worker (``pytest_collection_modifyitems``), so one instance serves them all."""
    instance = RayInstance()
    yield instance
    instance.ray.shutdown()


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Tests of the shared Ray instance form one xdist group (``--dist loadgroup``)."""
    for item in items:
        if "ray_local" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.xdist_group("ray"))


@pytest.fixture
def tiny_sequence(tmp_path: Path) -> Path:
    """A static, well-formed sequence folder (``write_tiny_sequence`` defaults)."""
    return write_tiny_sequence(tmp_path / "seq")


@pytest.fixture(scope="module")
def pinned_revisions() -> Iterator[None]:
    """Fixed code and training revisions for a study module (``pytestmark = usefixtures("pinned_revisions")``)."""
    from tests.support.studies import pinned_revisions as pinned  # imports torch: only for the study modules

    with pinned():
        yield
