"""Training refuses a suite without a validation split instead of validating on the training data."""
from __future__ import annotations

import pytest

from hybrid_tio.core.errors import DataError
from hybrid_tio.learned.train import Run, TrainConfig


def test_an_empty_validation_split_is_an_error(tmp_path):
    (tmp_path / "manifest.yaml").write_text("train: [a, b]\nval: []\ntest: [c]\n")
    with pytest.raises(DataError, match="validation split is empty") as err:
        Run(TrainConfig(), tmp_path, tmp_path / "out", resume=False, progress=False)
    assert str(tmp_path / "manifest.yaml") in str(err.value)
