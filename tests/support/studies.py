"""Tiny budgets, training configs and a two-sequence simulated suite for the learning-study tests."""
from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
import yaml

from hybrid_tio.eval.studies.training import BudgetConfig
from hybrid_tio.learned.presets import ModelConfig
from hybrid_tio.learned.train import StageConfig, TrainConfig
from tests.support.models import tiny_model_config

SIZE = (32, 72)
"""Mini-suite image size (px): the conv6 map is 1 x 2, enough for the two-row pooling of one-encoder variants."""


def tiny_model(variant: str = "all_sf") -> ModelConfig:
    """A ``variant`` network for the mini suite's image size."""
    return tiny_model_config(variant, width=SIZE[0], height=SIZE[1], regressor_layers=1)


def tiny_train() -> TrainConfig:
    """One epoch per stage, no flow teacher, four-frame cuts."""
    cfg = TrainConfig(model=tiny_model())
    cfg.data.cut_length = 4
    cfg.flow = dataclasses.replace(cfg.flow, epochs=0)
    for s in ("teacher", "hallucination", "odometry", "finetune"):
        setattr(cfg, s, StageConfig(epochs=1, optimizer="adam", lr=1e-3, batch_cuts=2, lr_step_epochs=1))
    return cfg


def tiny_budget(**overrides: object) -> BudgetConfig:
    """A one-epoch budget over four cuts and one test sequence; ``overrides`` replace its fields."""
    args = dict(name="test", teacher_epochs=1, hallucination_epochs=1, odometry_epochs=1, finetune_epochs=0,
                nll_warmup_epochs=0, max_cuts_per_epoch=4, max_val_sequences=0, max_test_sequences=1)
    args.update(overrides)
    return BudgetConfig(**args)


def write_mini_suite(root: Path) -> Path:
    """Two 4 s hand-held sequences from the simulator (train: corridor; test: smoke with NUC-free frames)."""
    from hybrid_tio.sim.config import CameraRigConfig
    from hybrid_tio.sim.simulate import simulate_sequence
    from hybrid_tio.sim.suite import plan_suite

    rig = CameraRigConfig(width=SIZE[0], height=SIZE[1])
    entries = [e for e in plan_suite("smoke-mini", rig) if e.config.platform == "handheld"]
    for e in entries:
        simulate_sequence(e.config, root / e.name, progress=False)
    train = [e.name for e in entries if e.split == "train"]
    # two sequences only: validation reuses the training one (training refuses an empty validation split)
    doc = {"train": train, "val": train, "test": [e.name for e in entries if e.split == "test"]}
    (root / "manifest.yaml").write_text(yaml.safe_dump(doc))
    return root


@contextmanager
def pinned_revisions() -> Iterator[None]:
    """Fixed code and training revisions: other work edits the tree while the study tests run, and a rerun
    "with the same code" must hit the cache."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("hybrid_tio.eval.studies.cache.code_revision", lambda: "pinned-code")
        mp.setattr("hybrid_tio.eval.studies.training.training_revision", lambda: "pinned-training")
        yield
