"""Shared fixtures; the helpers behind them live in ``tests/support``."""
from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from tests.support.sequences import write_tiny_sequence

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
