"""conftest's autouse fixture: a test that seeds NumPy's or torch's global generator leaves the next test alone.

The two tests run in file order; the second fails if the first one's seeding leaked.
"""
from __future__ import annotations

import numpy as np
import torch

SEED = 5


def _torch_state_after_seeding() -> torch.Tensor:
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(SEED)
        return torch.get_rng_state()


def test_seeding_the_global_generators():
    np.random.seed(SEED)
    torch.manual_seed(SEED)
    assert torch.equal(torch.get_rng_state(), _torch_state_after_seeding())


def test_the_next_test_does_not_inherit_that_seed():
    np.testing.assert_raises(AssertionError, np.testing.assert_array_equal,
                             np.random.get_state()[1], np.random.RandomState(SEED).get_state()[1])
    assert not torch.equal(torch.get_rng_state(), _torch_state_after_seeding())
