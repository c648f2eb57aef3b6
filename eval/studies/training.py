"""Cached, shared training for the learning studies (``study ablation``, ``study rate``).

A *training unit* is one call sequence of ``hybrid_tio.learned.train.train`` into
``TRAIN_CACHE/<unit>/``; it is reused when the key stored there matches: the unit's ``TrainConfig``
(epochs of stages it never runs zeroed), its stages, the contents of the files it starts from, the
data (training manifest and every listed sequence's records) and the training code's revision
(``learned/`` and ``hybrid_tio/core/``). An unfinished unit with the same key resumes. Units:
* ``shared_huber``: (flow pre-training when configured,) the VINet teacher and the Huber Ψ_H;
* ``halluc_l2``: Ψ_H with the L2 loss against the same frozen teacher;
* ``<variant>`` / ``<variant>_multirate``: a variant's odometry and finetune stages started from the
  shared Ψ_H (copied into the variant's network) and the shared input normalisation, then its bundle.
Budgets (``quick``/``full``) set the epochs and the data limits; ``full_budget_estimate`` scales the
measured epoch times of a run to the ``full`` budget.
"""
from __future__ import annotations

import dataclasses
import json
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import yaml

from hybrid_tio.core import atomic
from hybrid_tio.core.config_tree import config_hash
from hybrid_tio.core.errors import ConfigError, DataError
from hybrid_tio.core.manifest import read_manifest
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.eval.studies.cache import content_hash, source_revision
from hybrid_tio.learned import checkpoint
from hybrid_tio.learned.dataset import PairDataset
from hybrid_tio.learned.model import build
from hybrid_tio.learned.presets import variant
from hybrid_tio.learned.train import TrainConfig, train, train_preset

Log = Callable[[str], None]
Platform = Literal["handheld", "robot", "all"]


def no_log(_: str) -> None:
    """Default log sink."""


# ----------------------------------------------------------------------------------------- budgets
@dataclass
class BudgetConfig:
    """How much training and evaluation a study spends (epochs per stage, data limits)."""

    name: str = "quick"
    """Budget name recorded in the outputs (``quick`` or ``full``)."""
    teacher_epochs: int = 2
    """Epochs of the VINet teacher (full: the compact preset's 6)."""
    hallucination_epochs: int = 2
    """Epochs of each hallucination stage, Huber and L2 (full: 4; paper: 200)."""
    odometry_epochs: int = 3
    """Epochs of each variant's odometry stage (full: 12; paper: 200)."""
    finetune_epochs: int = 0
    """Epochs of each variant's finetune stage (0: the odometry weights are packaged as they are; full: 2)."""
    nll_warmup_epochs: int = 1
    """Epochs on the regression loss before the covariance NLL (full: 5; TLIO: 10)."""
    max_cuts_per_epoch: int = 48
    """Training cuts (of ``data.cut_length`` pairs) per epoch (0 = all)."""
    max_train_sequences: int = 0
    """Training sequences used (0 = all of the platform's training split)."""
    max_val_sequences: int = 1
    """Validation sequences for per-epoch validation and covariance recalibration (0 = all)."""
    max_test_sequences: int = 3
    """Test sequences evaluated, in manifest order (0 = all of the platform's test split)."""


def budget(name: str) -> BudgetConfig:
    """``quick`` (about 25 min for the ablation on the paper suite on 2 shared CPU cores) or ``full``
    (the compact preset's schedule and cut limit on every sequence of the platform)."""
    if name == "quick":
        return BudgetConfig()
    if name == "full":
        p = train_preset("compact")
        return BudgetConfig(name="full", teacher_epochs=p.teacher.epochs, hallucination_epochs=p.hallucination.epochs,
                            odometry_epochs=p.odometry.epochs, finetune_epochs=p.finetune.epochs,
                            nll_warmup_epochs=p.uncertainty.nll_warmup_epochs, max_cuts_per_epoch=p.max_cuts_per_epoch,
                            max_train_sequences=0, max_val_sequences=0, max_test_sequences=0)
    raise ConfigError(f"unknown budget {name!r}; choose quick or full")


def budget_text(b: BudgetConfig) -> str:
    """One line describing a budget, for reports."""
    cuts = f"at most {b.max_cuts_per_epoch} cuts per epoch" if b.max_cuts_per_epoch else "every cut each epoch"
    return (f"{b.teacher_epochs} teacher, {b.hallucination_epochs} Ψ_H, {b.odometry_epochs} odometry and "
            f"{b.finetune_epochs} finetune epochs, {cuts}")


STAGE_EPOCHS = {"teacher": "teacher_epochs", "hallucination": "hallucination_epochs", "odometry": "odometry_epochs",
                "finetune": "finetune_epochs"}
"""Training stage -> the budget field giving its epochs."""


def without_stages(cfg: TrainConfig, stages: tuple[str, ...]) -> TrainConfig:
    """``cfg`` with zero epochs for ``stages``: a unit that never runs them must not be keyed by them."""
    return dataclasses.replace(cfg, **{s: dataclasses.replace(getattr(cfg, s), epochs=0) for s in stages})


def budgeted(cfg: TrainConfig, b: BudgetConfig) -> TrainConfig:
    """``cfg`` with the budget's epochs, NLL warm-up and cut limit."""
    stages = {s: dataclasses.replace(getattr(cfg, s), epochs=int(getattr(b, f))) for s, f in STAGE_EPOCHS.items()}
    out = dataclasses.replace(cfg, **stages, max_cuts_per_epoch=int(b.max_cuts_per_epoch))
    out.uncertainty = dataclasses.replace(cfg.uncertainty, nll_warmup_epochs=int(b.nll_warmup_epochs))
    return out


# ------------------------------------------------------------------------------------------- data
@dataclass
class Splits:
    """The sequences a study trains, validates and tests on (after the platform filter and budget)."""

    train: list[Path]
    val: list[Path]
    test: list[Path]
    unlimited: dict[str, list[Path]]
    """The platform's sequences per split before the budget's limits (for the ``full`` estimate)."""


def _limit(paths: list[Path], n: int) -> list[Path]:
    return list(paths) if n <= 0 else list(paths)[:n]


def select_splits(data_dir: Path, platform: Platform, b: BudgetConfig) -> Splits:
    """Manifest splits of ``data_dir`` restricted to ``platform`` and limited by the budget."""
    raw = read_manifest(data_dir)
    keep = {s: [p for p in raw[s] if platform == "all" or Sequence.open(p).platform == platform]
            for s in ("train", "val", "test")}
    for s in ("train", "test"):
        if not keep[s]:
            raise DataError(Path(data_dir) / "manifest.yaml", f"no {platform} sequence in the {s} split")
    return Splits(_limit(keep["train"], b.max_train_sequences), _limit(keep["val"], b.max_val_sequences),
                  _limit(keep["test"], b.max_test_sequences), keep)


def write_training_manifest(folder: Path, splits: Splits) -> Path:
    """``folder/manifest.yaml`` listing the selected train/val sequences, each reached through a link
    ``folder/sequences/<name>`` (manifest entries stay inside their folder); returns ``folder``."""
    links = folder / "sequences"
    links.mkdir(parents=True, exist_ok=True)
    names: dict[str, list[str]] = {"train": [], "val": [], "test": []}
    for split, paths in (("train", splits.train), ("val", splits.val)):
        for p in paths:
            link = links / p.name
            if link.is_symlink() and link.resolve() != p.resolve():
                link.unlink()
            if not link.is_symlink():
                link.symlink_to(p.resolve(), target_is_directory=True)
            names[split].append(f"sequences/{p.name}")
    atomic.write_text(folder / "manifest.yaml", yaml.safe_dump(names, sort_keys=False))
    return folder


def data_key(manifest_dir: Path) -> str:
    """Hash of a training manifest and of every listed sequence's records (yaml, stream indexes, GT)."""
    parts = [content_hash(manifest_dir / "manifest.yaml")]
    splits = read_manifest(manifest_dir)
    for p in splits["train"] + splits["val"]:
        files = ("sequence.yaml", "groundtruth.tum", "imu/data.csv", "thermal/data.csv", "rgb/data.csv")
        parts += [content_hash(p / f) for f in files]
    return config_hash({}, *parts)


TRAINING_SOURCES = ("learned", "hybrid_tio/core")
"""Source folders whose code decides a trained model (a training unit's key includes their hash)."""


def training_revision() -> str:
    """Hash of the training code (``TRAINING_SOURCES``). Unlike ``studies.cache.code_revision`` it does
    not change when estimators or studies are edited, so those edits never retrain a model."""
    return source_revision(TRAINING_SOURCES)


# ------------------------------------------------------------------------------- cached training
KEY_FILE = "study_key.txt"
"""In a training-unit folder: the key it was trained under."""
DONE_FILE = "study_done.json"
"""In a training-unit folder: written when all its stages finished (wall time, s)."""


@dataclass
class TrainUnit:
    """One cached training job: ``stages`` of ``learned.train.train`` into ``TRAIN_CACHE/name``."""

    name: str
    cfg: TrainConfig
    stages: tuple[str, ...]
    """Stages in order (``all`` = the variant's remaining stages, then the model bundle)."""
    product: str
    """File (relative to the unit folder) whose existence means the unit is complete."""
    inputs: tuple[Path, ...] = ()
    """Files the unit starts from (their contents are part of the key)."""
    prepare: Callable[[Path], None] | None = None
    """Writes the starting files into a fresh unit folder."""


@dataclass
class TrainLog:
    """What cached training did: per unit, whether it was reused, and its wall time (s)."""

    units: dict[str, dict] = field(default_factory=dict)

    @property
    def trained(self) -> int:
        """Units trained (not reused) in this call."""
        return sum(not u["reused"] for u in self.units.values())


def unit_key(unit: TrainUnit, data: str) -> str:
    """Cache key of a training unit: its config, stages, starting files, data and training code."""
    inputs = (content_hash(p) for p in unit.inputs)
    return config_hash(unit.cfg, "train-unit", training_revision(), data, *unit.stages, *inputs)


def ensure_trained(unit: TrainUnit, manifest_dir: Path, cache: Path, record: TrainLog, log: Log = no_log) -> Path:
    """Train ``unit`` unless ``cache/name`` holds it under the same key; an unfinished unit with the
    same key resumes after its last completed epoch, any other folder content is replaced. Returns
    the unit folder."""
    folder = cache / unit.name
    key = unit_key(unit, data_key(manifest_dir))
    marker, done = folder / KEY_FILE, folder / DONE_FILE
    same = marker.is_file() and marker.read_text().strip() == key
    if same and done.is_file() and (folder / unit.product).is_file():
        record.units[unit.name] = {"reused": True, **json.loads(done.read_text())}
        return folder
    if not same:
        if folder.exists():
            shutil.rmtree(folder)
        folder.mkdir(parents=True)
        if unit.prepare is not None:
            unit.prepare(folder)
        atomic.write_text(marker, key + "\n")
    log(f"training {unit.name}: {', '.join(unit.stages)}")
    t0 = time.perf_counter()
    for stage in unit.stages:
        if stage != "all" and (folder / f"{stage}.safetensors").is_file():
            continue
        train(stage, unit.cfg, manifest_dir, folder, resume=True, progress=False)
    info = {"wall_s": time.perf_counter() - t0, "stages": list(unit.stages)}
    atomic.write_text(done, json.dumps(info))
    record.units[unit.name] = {"reused": False, **info}
    return folder


def transplant_hallucination(src: Path, cfg: TrainConfig, dst: Path) -> None:
    """Write ``dst``: a ``cfg.model`` network (seeded initialisation) carrying the Ψ_H of ``src`` (a
    hallucination-stage checkpoint of any variant with Ψ_H); the odometry stage starts from it."""
    donor_cfg = checkpoint.read_config(src)
    donor = build(donor_cfg)
    checkpoint.load_weights(src, donor, donor_cfg)
    torch.manual_seed(cfg.seed)
    model = build(cfg.model)
    if model.halluc is None or donor.halluc is None:
        raise ConfigError(f"{src}: both networks need a hallucination encoder "
                          f"({cfg.model.variant!r}, {donor_cfg.variant!r})")
    model.halluc.load_state_dict(donor.halluc.state_dict())
    checkpoint.save_weights(dst, model, cfg.model, stage="hallucination", transplanted_from=str(src))


def _copier(src: Path, names: tuple[str, ...]) -> Callable[[Path], None]:
    def prepare(folder: Path) -> None:
        for n in names:
            shutil.copy2(src / n, folder / n)
    return prepare


def shared_unit(base: TrainConfig) -> TrainUnit:
    """(Flow pre-training when configured,) teacher and Huber Ψ_H, trained once for every variant
    (network: the three-modality ``all_sf``)."""
    cfg = dataclasses.replace(without_stages(base, ("odometry", "finetune")),
                              model=dataclasses.replace(base.model, variant="all_sf"), hallucination_loss="huber")
    stages = (("flow",) if cfg.flow.epochs > 0 else ()) + ("teacher", "hallucination")
    return TrainUnit("shared_huber", cfg, stages, "hallucination.safetensors")


def l2_unit(base: TrainConfig, shared_dir: Path) -> TrainUnit:
    """Ψ_H trained with the L2 loss against the shared frozen teacher, from the same initialisation (Table I)."""
    cfg = dataclasses.replace(without_stages(shared_unit(base).cfg, ("teacher",)), hallucination_loss="l2")
    flow = ("flow.safetensors",) if (shared_dir / "flow.safetensors").is_file() else ()
    files = ("teacher.safetensors", "normalisation.json", *flow)
    return TrainUnit("halluc_l2", cfg, ("hallucination",), "hallucination.safetensors",
                     tuple(shared_dir / f for f in files), _copier(shared_dir, files))


def variant_unit(base: TrainConfig, name: str, shared_dir: Path | None, unit_name: str | None = None) -> TrainUnit:
    """Variant ``name``'s odometry/finetune unit and bundle, started from the shared Ψ_H and input
    normalisation in ``shared_dir`` (None: a variant without Ψ_H computes the same normalisation itself)."""
    cfg = dataclasses.replace(without_stages(base, ("teacher", "hallucination")),
                              model=dataclasses.replace(base.model, variant=name))
    has_h = variant(name).halluc
    if shared_dir is None:
        if has_h:
            raise ConfigError(f"variant {name!r} needs the shared hallucination encoder")
        return TrainUnit(unit_name or name, cfg, ("all",), "model/config.yaml")
    copies = ["normalisation.json"] + (["flow.safetensors"] if (shared_dir / "flow.safetensors").is_file() else [])
    inputs = [shared_dir / n for n in copies]
    if has_h:
        inputs += [shared_dir / "teacher.safetensors", shared_dir / "hallucination.safetensors"]

    def prepare(folder: Path) -> None:
        for n in copies:
            shutil.copy2(shared_dir / n, folder / n)
        if has_h:
            shutil.copy2(shared_dir / "teacher.safetensors", folder / "teacher.safetensors")
            name_h = "hallucination.safetensors"
            transplant_hallucination(shared_dir / name_h, cfg, folder / name_h)
    return TrainUnit(unit_name or name, cfg, ("all",), "model/config.yaml", tuple(inputs), prepare)


def stage_epoch_times(folder: Path) -> dict[str, list[float]]:
    """Per stage, the wall time (s) of each epoch in the unit's ``metrics.csv`` (validation included)."""
    path = folder / "metrics.csv"
    if not path.is_file():
        return {}
    lines = path.read_text().splitlines()
    head = lines[0].split(",")
    out: dict[str, list[float]] = {}
    for ln in lines[1:]:
        row = dict(zip(head, ln.split(",")))
        out.setdefault(row["stage"], []).append(float(row["wall_s"]))
    return out


def cut_counts(paths: list[Path], cfg: TrainConfig) -> tuple[int, int]:
    """(cuts of one training epoch, deterministic validation cuts) over ``paths``."""
    if not paths:
        return 0, 0
    m = cfg.model
    ds = PairDataset([Sequence.open(p) for p in paths], m.width, m.height, m.imu_samples, cfg.data)
    return len(ds.epoch_cuts(np.random.default_rng(0))), len(ds.all_cuts())


def full_budget_estimate(cache: Path, units: list[TrainUnit], quick: BudgetConfig, full: BudgetConfig, splits: Splits,
                         cfg: TrainConfig, eval_wall_s: float) -> dict:
    """Estimated wall time (s) of the ``full`` budget from this run's measured epoch times: each stage's
    mean epoch time scaled by the ratio of (training + validation) cuts, times the full epochs; the
    evaluation scaled by the number of test sequences. A validation cut is costed like a training
    cut (it is cheaper), so the estimate leans high."""
    q_train, _ = cut_counts(splits.train, cfg)
    _, q_val = cut_counts(splits.val or splits.train, cfg)
    f_train, _ = cut_counts(splits.unlimited["train"], cfg)
    _, f_val = cut_counts(splits.unlimited["val"] or splits.unlimited["train"], cfg)
    per_epoch = lambda n, b: min(n, b.max_cuts_per_epoch) if b.max_cuts_per_epoch else n  # noqa: E731
    ratio = (per_epoch(f_train, full) + f_val) / max(per_epoch(q_train, quick) + q_val, 1)
    per_unit = {}
    for u in units:
        times = stage_epoch_times(cache / u.name)
        stages = [s for s in STAGE_EPOCHS if (u.stages == ("all",) and s in ("odometry", "finetune")) or s in u.stages]
        total = 0.0
        for s in stages:
            epoch = times.get(s) or times.get("odometry") or []
            if epoch:
                total += float(np.mean(epoch)) * ratio * getattr(full, STAGE_EPOCHS[s])
        per_unit[u.name] = total
    n_test = max(len(splits.test), 1)
    eval_s = eval_wall_s * len(splits.unlimited["test"]) / n_test
    return {"label": "estimate", "train_s": float(sum(per_unit.values())), "eval_s": float(eval_s),
            "total_s": float(sum(per_unit.values()) + eval_s), "per_unit_s": per_unit, "cut_ratio": float(ratio),
            "basis": "mean epoch wall time of this run x (full / quick cuts per epoch) x full epochs; "
                     "evaluation x test sequences"}


def sized(cfg: TrainConfig, seq_path: Path) -> TrainConfig:
    """``cfg`` with the network's input size set to the sequence's thermal size (px)."""
    cam = Sequence.open(seq_path).sensors.thermal
    return dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, width=cam.width, height=cam.height))


@dataclass
class TrainingSetup:
    """What every learning study starts from: its splits, their cached training manifest and the base
    training config (input size from the data, epochs from the budget)."""

    cache: Path
    """Folder of cached trained models."""
    splits: Splits
    """Train/validation/test sequences after the platform filter and budget."""
    manifest_dir: Path
    """Folder holding the training manifest of ``splits``."""
    base: TrainConfig
    """The study's training config, sized and budgeted."""


def prepare_training(data_dir: str | Path, out_dir: Path, train_cache: str | Path | None, platform: Platform,
                     b: BudgetConfig, train_cfg: TrainConfig) -> TrainingSetup:
    """Select the splits, write their manifest into the cache (default ``out_dir/train``) and size and
    budget ``train_cfg``."""
    cache = Path(train_cache) if train_cache else out_dir / "train"
    splits = select_splits(Path(data_dir), platform, b)
    manifest_dir = write_training_manifest(cache / "data", splits)
    return TrainingSetup(cache, splits, manifest_dir, budgeted(sized(train_cfg, splits.train[0]), b))
