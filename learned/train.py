"""Training stages of DeepTIO: flow (optical-flow pre-training of the FlowNetS encoders on simulated
ground-truth flow, ``hybrid_tio.learned.flow_pretrain``), teacher (VINet on RGB + IMU),
hallucination (Ψ_H imitates the frozen teacher's visual features, both standardised as the fusion
sees them: ``model.standardise``), odometry (everything else, Ψ_H frozen), finetune (alternately
freezing selective fusion and the regressor), then covariance recalibration and the model bundle.

Run folder (``--out``): ``config.yaml`` (the resolved ``TrainConfig``), ``normalisation.json``
(training-split statistics), ``git_revision.txt`` (one line per invocation; a resumed run appends ``REV
(resumed)``), ``flow.safetensors`` (pre-trained encoder, the
initialisation of every FlowNetS encoder of the later stages), ``metrics.csv`` (one row per stage and epoch;
``wall_s`` is the epoch's seconds, training and validation, except in the flow stage: seconds since the stage
started, rendering included),
``state_<stage>.safetensors`` (resumable, rewritten atomically after every epoch),
``<stage>.safetensors`` (the stage's weights, the next stage's only input) and ``model/`` (the
bundle ``hybrid-tio run --model`` reads). Epoch e of stage s draws its cuts and dropout masks from
seeds derived from (seed, s, e) only, so a resumed run repeats an uninterrupted one exactly.
Under ``torchrun`` each rank takes an equal share of every global batch and DistributedDataParallel
averages the gradients (gloo on CPU, nccl on GPU); rank 0 writes the files.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import torch.distributed as dist
from safetensors.torch import load_file, save_file
from torch import nn
from tqdm import tqdm

from hybrid_tio.core import atomic
from hybrid_tio.core.config_tree import load_yaml, save_yaml, to_dict
from hybrid_tio.core.errors import ConfigError, DataError
from hybrid_tio.core.manifest import read_manifest
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.factors.baseline_config import ClockConfig
from hybrid_tio.factors.clock import on_camera_clock
from hybrid_tio.learned import augment, checkpoint, normalisation
from hybrid_tio.learned.augment import ImuAugmentConfig
from hybrid_tio.learned.bundle import BundleConfig, save_bundle
from hybrid_tio.learned.dataset import Batch, DataConfig, PairDataset
from hybrid_tio.learned.encoders import FlowNetSEncoder
from hybrid_tio.learned.flow_pretrain import (
    FlowHeads,
    FlowPretrainConfig,
    multiscale_epe,
    pretrain_encoder,
    render_flow_pairs,
)
from hybrid_tio.learned.imu_prior import fit_imu_skip
from hybrid_tio.learned.losses import PoseLossConfig, gaussian_nll, hallucination_loss, pose_loss
from hybrid_tio.learned.model import DeepTIO, build
from hybrid_tio.learned.normalisation import Normalisation
from hybrid_tio.learned.presets import ModelConfig, preset, variant
from hybrid_tio.learned.validation import as_tensor, calibration_metrics, image_dependence, pose_errors, spread

STAGES: tuple[str, ...] = ("flow", "teacher", "hallucination", "odometry", "finetune")
"""Stage order of ``--stage all``."""


@dataclass
class StageConfig:
    """Optimiser and length of one stage."""

    epochs: int = 200
    """Epochs (paper: 200 for both stages)."""
    optimizer: Literal["adam", "rmsprop", "sgd"] = "adam"
    """Optimiser (paper: Adam for the hallucination, RMSProp for the odometry stage; sgd for gradient checks)."""
    lr: float = 1e-4
    """Initial learning rate (paper: 1e-4 hallucination, 1e-3 odometry)."""
    lr_step_epochs: int = 25
    """Epochs between learning-rate drops (paper: 25)."""
    lr_drop: float = 0.25
    """Fraction the learning rate drops by at each step (paper: 25 %)."""
    batch_cuts: int = 4
    """Cuts of consecutive pairs per optimiser step (global, over all DDP ranks)."""
    imu_dropout: float | None = None
    """Fraction of this stage's cuts whose IMU windows are dropped; None: ``imu_augment.dropout`` (stages that
    read no IMU ignore it)."""


@dataclass
class UncertaintyConfig:
    """Covariance-head training (TLIO schedule)."""

    nll_warmup_epochs: int = 10
    """Epochs trained on the regression loss alone before switching to the NLL (TLIO: 10)."""
    beta: float = 0.0
    """beta of beta-NLL against variance collapse (0 = plain NLL; Seitzer et al. suggest 0.5)."""


@dataclass
class TrainConfig:
    """Everything a training run depends on."""

    model: ModelConfig = field(default_factory=ModelConfig)
    """Network."""
    data: DataConfig = field(default_factory=DataConfig)
    """Pairs and cuts."""
    loss: PoseLossConfig = field(default_factory=PoseLossConfig)
    """Regression loss (paper eq. 6 on radian labels)."""
    uncertainty: UncertaintyConfig = field(default_factory=UncertaintyConfig)
    """NLL schedule."""
    flow: FlowPretrainConfig = field(default_factory=FlowPretrainConfig)
    """Optical-flow pre-training (replaces the paper's FlowNetSimple initialisation)."""
    hallucination_loss: Literal["huber", "l2"] = "huber"
    """Hallucination loss (paper: Huber, delta = 1; l2 for the Table I comparison)."""
    teacher: StageConfig = field(default_factory=lambda: StageConfig(optimizer="adam", lr=1e-4))
    """VINet teacher on RGB + IMU."""
    hallucination: StageConfig = field(default_factory=lambda: StageConfig(optimizer="adam", lr=1e-4))
    """Ψ_H against the frozen teacher (paper: Adam, 1e-4, 200 epochs)."""
    odometry: StageConfig = field(default_factory=lambda: StageConfig(optimizer="rmsprop", lr=1e-3))
    """The rest with Ψ_H frozen (paper: RMSProp, 1e-3, -25 % every 25 epochs, 200 epochs)."""
    finetune: StageConfig = field(default_factory=lambda: StageConfig(epochs=20, optimizer="rmsprop", lr=1e-4))
    """Alternately freeze selective fusion (even epochs) and the regressor (odd epochs)."""
    imu_augment: ImuAugmentConfig = field(default_factory=ImuAugmentConfig)
    """IMU dropout and clock-offset corruption of training cuts (teacher, odometry, finetune;
    ``hybrid_tio.learned.augment``)."""
    bf16_autocast: bool = False
    """Run the training forward passes under bf16 autocast (weights, gradients and optimiser stay fp32)."""
    grad_clip: float = 10.0
    """Gradient-norm clip (TLIO clips gradients)."""
    max_cuts_per_epoch: int = 0
    """Upper bound on cuts per epoch (0 = all)."""
    max_val_cuts: int = 100
    """Validation cuts per epoch, evenly spread over the split (0 = all); recalibration uses them all."""
    seed: int = 0
    """Seed of initialisation, cut order and dropout."""
    imu_clock: Literal["camera", "recorded"] = "camera"
    """Clock of the training and validation IMU streams. camera: moved by the image-based offset estimate every
    mode shares (``factors.clock.on_camera_clock``), as ``run --mode end2end`` does before the network reads it,
    so a misaligned sequence trains on the IMU of its image pairs (``imu_augment`` still shifts some cuts; the
    offsets applied are in ``imu_clock.json``); recorded: the IMU as recorded (the models trained before this
    field)."""
    train_thermal_encoder: bool = True
    """Train Ψ_T's FlowNetS encoder in the odometry and finetune stages. False: it keeps the weights it starts
    from (``flow.safetensors``, or random without the flow stage). A linear probe of pooled features on the
    validation pairs of data/suite_v2 (rotation RMSE per 15 Hz pair; mean predictor 1.92 deg): the
    flow-pretrained encoder 1.39-1.44 deg, the shipped model's trained Ψ_T 1.92-1.94 deg (no motion left), its
    frozen Ψ_H 1.49-1.54 deg (``benchmarks/encoder_probe.py``, ridge 0.01-1)."""
    image_dependence_every: int = 0
    """Every this many odometry and finetune epochs, add the validation image dependence (per-pair RMSE with the
    thermal frames shuffled in time / real, ``image_dependence``) to ``metrics.csv`` (0 = only at packaging). Per-pair
    losses can be met without the images: a run on the paper-plus suite reached the shipped run's validation
    errors with a ratio of 0.999."""
    package_from: Literal["finetune", "odometry"] = "finetune"
    """Stage whose weights ``model/`` packages: ``finetune`` (the paper's schedule), or ``odometry`` where the
    validation rows of ``metrics.csv`` show the fine-tuning worsened the pose errors (``--resume`` re-packages a
    finished run without training)."""


def train_preset(name: str, variant_name: str = "all_sf") -> TrainConfig:
    """Training config for a model preset.

    ``compact`` is a short budget (``--stage all`` took 12 min 45 s on 2 shared cores at load 5-10, 2026-12-13; the
    suite size does not change it): every epoch draws at most 320 cuts (80 steps of 4 cuts of 8 pairs), pairs at about
    4.5 Hz, global thermal normalisation, no flow pre-training and no IMU augmentation. The studies (ablation,
    rate) train on it. The shipped model used a longer recipe on top of it (``highpass`` frames, pairs at 15 Hz,
    flow pre-training, IMU augmentation, 64 odometry epochs): its ``--set`` options are in
    ``models/compact/MODEL_CARD.md``.
    """
    cfg = TrainConfig(model=preset(name, variant_name))
    if name == "compact":
        cfg.max_cuts_per_epoch = 320
        cfg.flow = dataclasses.replace(cfg.flow, epochs=0)
        cfg.teacher = StageConfig(epochs=6, optimizer="adam", lr=1e-3, lr_step_epochs=3)
        cfg.hallucination = StageConfig(epochs=4, optimizer="adam", lr=1e-3, lr_step_epochs=2)
        cfg.odometry = StageConfig(epochs=24, optimizer="rmsprop", lr=1e-3, lr_step_epochs=8)
        cfg.finetune = StageConfig(epochs=4, optimizer="rmsprop", lr=2e-4, lr_step_epochs=2)
        cfg.uncertainty = UncertaintyConfig(nll_warmup_epochs=12)
    return cfg


# ------------------------------------------------------------------------------------ utilities
@dataclass
class Dist:
    """Process group facts (rank 0 of 1 without torchrun)."""

    rank: int = 0
    world: int = 1

    @property
    def main(self) -> bool:
        return self.rank == 0


def init_distributed() -> Dist:
    """Join the torchrun process group when ``WORLD_SIZE`` > 1."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Dist()
    if not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    return Dist(dist.get_rank(), dist.get_world_size())


def _seed(*parts: int) -> int:
    return int(np.random.SeedSequence(list(parts)).generate_state(1)[0])


def git_revision() -> str:
    """``git describe`` of the source tree, or ``unknown``."""
    try:
        out = subprocess.run(
            ["git", "describe", "--always", "--dirty"],
            cwd=Path(__file__).parent,
            capture_output=True,
            text=True,
            timeout=10,
        )
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _make_optimizer(params: list[nn.Parameter], sc: StageConfig):
    kinds = {"adam": torch.optim.Adam, "rmsprop": torch.optim.RMSprop, "sgd": torch.optim.SGD}
    opt = kinds[sc.optimizer](params, lr=sc.lr)
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=sc.lr_step_epochs, gamma=1.0 - sc.lr_drop)
    return opt, sched


def _freeze(module: nn.Module | None, frozen: bool) -> None:
    if module is not None:
        for p in module.parameters():
            p.requires_grad_(not frozen)


def odometry_loss(out: dict, y: torch.Tensor, use_nll: bool, cfg: TrainConfig) -> torch.Tensor:
    """Regression loss during the warm-up, then the (beta-)NLL of ``e = y_hat - y`` under L L^T."""
    if not use_nll:
        return pose_loss(out["t"], out["r"], y, cfg.loss)
    e = torch.cat([out["t"], out["r"]], dim=-1) - y
    return gaussian_nll(e, out["L"], out["log_diag"], cfg.uncertainty.beta)


# ------------------------------------------------------------------------------------ the run
class Run:
    """One run folder and the data it trains on."""

    def __init__(
        self,
        cfg: TrainConfig,
        data_root: Path,
        out: Path,
        resume: bool,
        dist_: Dist | None = None,
        progress: bool = True,
    ):
        self.cfg = cfg
        self.out = Path(out)
        self.resume = resume
        self.d = dist_ or init_distributed()
        self.progress = progress and self.d.main
        self.device = torch.device(
            f"cuda:{self.d.rank % max(torch.cuda.device_count(), 1)}" if torch.cuda.is_available() else "cpu"
        )
        splits = read_manifest(data_root)
        if not splits["val"]:  # early stopping, the checkpoint choice and recalibration need held-out data
            raise DataError(Path(data_root) / "manifest.yaml", "the validation split is empty (a training split "
                            "is no stand-in: recalibrating on it would fit the covariance to data the model saw)")
        self.out.mkdir(parents=True, exist_ok=True)
        self._record_config()
        self.train_seqs, self.val_seqs = (self._on_training_clock([Sequence.open(p) for p in splits[split]])
                                          for split in ("train", "val"))
        self._datasets: dict[tuple[str, bool], PairDataset] = {}
        self.norm = self._normalisation()

    # -- records
    def _record_config(self) -> None:
        path = self.out / "config.yaml"
        if path.is_file():
            saved = load_yaml(path, TrainConfig)
            if to_dict(saved.model) != to_dict(self.cfg.model):
                raise ConfigError(f"{path}: this run folder holds a different model config; use another --out")
        if self.d.main:
            save_yaml(path, self.cfg)
            rev = self.out / "git_revision.txt"
            earlier = rev.read_text() if self.resume and rev.is_file() else ""
            atomic.write_text(rev, earlier + git_revision() + (" (resumed)" if earlier else "") + "\n")

    def _on_training_clock(self, seqs: list[Sequence]) -> list[Sequence]:
        """``seqs`` with their IMU on ``cfg.imu_clock``. The applied offsets (s) are recorded in ``imu_clock.json``;
        a sequence already recorded there (a resumed run) gets its recorded offset, not a second estimate."""
        if self.cfg.imu_clock == "recorded":
            return seqs
        path = self.out / "imu_clock.json"
        record = json.loads(path.read_text()) if path.is_file() else {}
        moved = [on_camera_clock(s, ClockConfig(offset=record[s.name]["offset_s"]) if s.name in record
                                 else ClockConfig()) for s in seqs]
        new = {c.seq.name: {"offset_s": c.offset_s, "observable": c.observable} for c in moved
               if c.seq.name not in record}
        if new and self.d.main:
            atomic.write_text(path, json.dumps({**record, **new}, indent=1, sort_keys=True) + "\n")
        return [c.seq for c in moved]

    def dataset(self, split: str, rgb: bool) -> PairDataset:
        key = (split, rgb)
        if key not in self._datasets:
            seqs = self.train_seqs if split == "train" else self.val_seqs
            self._datasets[key] = PairDataset(
                seqs,
                self.cfg.model.width,
                self.cfg.model.height,
                self.cfg.model.imu_samples,
                self.cfg.data,
                need_rgb=rgb,
            )
        return self._datasets[key]

    def _normalisation(self) -> Normalisation:
        path = self.out / "normalisation.json"
        if path.is_file():
            return normalisation.load(path)
        has_rgb = all(s.rgb is not None for s in self.train_seqs)
        ds = self.dataset("train", has_rgb)
        cuts = spread(ds.all_cuts(), 200)
        if not cuts:
            raise ConfigError(f"the training split has no cut of {self.cfg.data.cut_length} pairs")
        frames = sorted({(c.seq, int(i)) for c in cuts for i in c.frames})
        th = [ds.data[s].thermal(i) for s, i in frames]
        rgb = [ds.data[s].rgb(i) for s, i in frames] if has_rgb else []
        norm = normalisation.compute(th, rgb, ds.raw_imu_windows(cuts), self.cfg.data.thermal_norm)
        if self.d.main:
            normalisation.save(path, norm)
        return norm

    # -- generic epoch loop
    def _epochs(
        self,
        stage: str,
        sc: StageConfig,
        models: dict[str, nn.Module],
        params: list[nn.Parameter],
        step_loss: Callable[[Batch, int], torch.Tensor],
        validate: Callable[[int], dict[str, float]],
        ds: PairDataset,
        before_epoch: Callable[[int], None] | None = None,
        corrupt_imu: bool = False,
    ) -> None:
        state_path = self.out / f"state_{stage}.safetensors"
        opt, sched = _make_optimizer(params, sc)
        start = 0
        if state_path.is_file():
            if not self.resume:
                raise ConfigError(f"{state_path} exists: pass --resume to continue that run or choose another --out")
            start = checkpoint.load_train_state(state_path, models, opt, sched)["epoch"] + 1
        if sc.batch_cuts % self.d.world:
            raise ConfigError(f"batch_cuts {sc.batch_cuts} is not divisible by the {self.d.world} DDP ranks")
        stage_id = STAGES.index(stage)
        corruption = self._imu_augment(sc) if corrupt_imu else None
        for epoch in range(start, sc.epochs):
            t0 = time.perf_counter()
            if before_epoch:
                before_epoch(epoch)
            rng = np.random.default_rng(_seed(self.cfg.seed, stage_id, epoch))
            torch.manual_seed(_seed(self.cfg.seed, stage_id, epoch, 1 + self.d.rank))
            cuts = ds.epoch_cuts(rng)
            if self.cfg.max_cuts_per_epoch:
                cuts = cuts[: self.cfg.max_cuts_per_epoch]
            n_steps = len(cuts) // sc.batch_cuts
            if n_steps == 0:
                raise ConfigError(f"stage {stage}: {len(cuts)} cuts are fewer than one batch of {sc.batch_cuts}")
            losses = []
            t_steps = time.perf_counter()
            bar = tqdm(
                range(n_steps),
                desc=f"{stage} {epoch + 1}/{sc.epochs}",
                disable=not self.progress,
                mininterval=2.0,
                leave=False,
            )
            for k in bar:
                mine = cuts[k * sc.batch_cuts : (k + 1) * sc.batch_cuts][self.d.rank :: self.d.world]
                loss = self._step_loss(
                    step_loss, ds, mine, epoch, corruption, _seed(self.cfg.seed, stage_id, epoch, 2 + self.d.rank, k)
                )
                opt.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_([p for p in params if p.grad is not None], self.cfg.grad_clip)
                opt.step()
                losses.append(float(loss.detach()))
                bar.set_postfix(loss=f"{losses[-1]:.4g}", refresh=False)
            pairs_per_s = n_steps * sc.batch_cuts * self.cfg.data.cut_length / (time.perf_counter() - t_steps)
            lr = opt.param_groups[0]["lr"]
            sched.step()
            metrics = validate(epoch)
            if self.d.main:
                self._append_metrics(
                    {
                        "stage": stage,
                        "epoch": epoch,
                        "lr": lr,
                        "train_loss": float(np.mean(losses)),
                        **metrics,
                        "pairs_per_s": pairs_per_s,
                        "wall_s": time.perf_counter() - t0,
                    }
                )
                checkpoint.save_train_state(state_path, models, opt, sched, {"stage": stage, "epoch": epoch})
            if self.d.world > 1:
                dist.barrier()

    def _step_loss(
        self,
        step_loss: Callable[[Batch, int], torch.Tensor],
        ds: PairDataset,
        cuts: list,
        epoch: int,
        corruption: augment.ImuAugmentConfig | None,
        seed: int,
    ) -> torch.Tensor:
        """One batch's loss: IMU corruption (``corruption``; None where the stage reads no IMU), bf16 autocast if
        set."""
        if corruption is not None and corruption.active():
            c = augment.draw(corruption, len(cuts), np.random.default_rng(seed))
            b = ds.batch(cuts, self.norm, imu_shift_ns=c.shift_ns)
            b.imu = augment.drop(b.imu, c.dropped)
        else:
            b = ds.batch(cuts, self.norm)
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.cfg.bf16_autocast):
            return step_loss(b, epoch)

    def _imu_augment(self, sc: StageConfig) -> augment.ImuAugmentConfig:
        """The run's IMU corruption with the stage's own dropout fraction, if it has one."""
        if sc.imu_dropout is None:
            return self.cfg.imu_augment
        if not 0.0 <= sc.imu_dropout <= 1.0:
            raise ConfigError(f"imu_dropout {sc.imu_dropout} of a stage must be in [0, 1]")
        return dataclasses.replace(self.cfg.imu_augment, dropout=sc.imu_dropout)

    def _append_metrics(self, row: dict) -> None:
        path = self.out / "metrics.csv"
        rows: list[dict] = []
        if path.is_file():
            lines = path.read_text().splitlines()
            head = lines[0].split(",")
            rows = [dict(zip(head, ln.split(","))) for ln in lines[1:] if ln]
            rows = [r for r in rows if not (r["stage"] == row["stage"] and int(r["epoch"]) >= row["epoch"])]
        rows.append({k: (f"{v:.6g}" if isinstance(v, float) else str(v)) for k, v in row.items()})
        cols = list(dict.fromkeys(k for r in rows for k in r))
        text = ",".join(cols) + "\n" + "".join(",".join(str(r.get(c, "")) for c in cols) + "\n" for r in rows)
        atomic.write_text(path, text)

    def _wrap(self, module: nn.Module) -> nn.Module:
        if self.d.world == 1:
            return module
        return nn.parallel.DistributedDataParallel(module, find_unused_parameters=True)

    def _save_stage(self, stage: str, model: nn.Module) -> None:
        if self.d.main:
            checkpoint.save_weights(self.out / f"{stage}.safetensors", model, self.cfg.model, stage=stage)
        if self.d.world > 1:
            dist.barrier()

    def _load_stage(self, stage: str, model: nn.Module) -> None:
        path = self.out / f"{stage}.safetensors"
        if not path.is_file():
            raise ConfigError(f"{path} not found: run --stage {stage} first")
        checkpoint.load_weights(path, model, self.cfg.model)

    def _new(self, teacher: bool) -> nn.Module:
        """A fresh model; its FlowNetS encoders start from ``flow.safetensors`` when that exists, the teacher's RGB
        encoder from ``flow_rgb.safetensors`` when that exists."""
        torch.manual_seed(_seed(self.cfg.seed, 99, int(teacher)))
        model = build(self.cfg.model, teacher=teacher)
        thermal, rgb = self.out / "flow.safetensors", self.out / "flow_rgb.safetensors"
        states: dict[Path, dict[str, torch.Tensor]] = {}
        for name in ("thermal", "halluc", "visual"):
            branch = getattr(model, name, None)
            path = rgb if name == "visual" and rgb.is_file() else thermal
            if branch is not None and path.is_file():
                if path not in states:
                    states[path] = load_file(str(path))
                checkpoint.check_state(path, branch.encoder, states[path])
                branch.encoder.load_state_dict(states[path])
        return model.to(self.device)

    def _odo_validate(self, model: nn.Module, teacher: bool) -> Callable[[int], dict[str, float]]:
        every = 0 if teacher else self.cfg.image_dependence_every

        def run(epoch: int) -> dict[str, float]:
            e, cov = pose_errors(
                model, self.dataset("val", teacher), self.norm, teacher, self.device, self.cfg.max_val_cuts
            )
            out = {f"val_{k}": v for k, v in calibration_metrics(e, cov).items()}
            if every and (epoch + 1) % every == 0:
                dep = image_dependence(model, self.val_seqs, self.cfg.model, self.cfg.data, self.cfg.seed, self.norm,
                                       self.device, self.cfg.max_val_cuts)
                out.update(val_shuffled_thermal_t_ratio=dep["t_ratio"], val_shuffled_thermal_r_ratio=dep["r_ratio"])
            model.train()
            return out

        return run

    # -- stages
    @property
    def rgb_flow(self) -> bool:
        """Whether the flow stage also pre-trains the teacher's RGB encoder (``flow.rgb_epochs``, a teacher)."""
        return self.cfg.flow.rgb_epochs > 0 and variant(self.cfg.model.variant).halluc

    def flow(self) -> None:
        """Pre-train the thermal encoder (``flow.safetensors``) and, with ``flow.rgb_epochs``, the teacher's RGB
        encoder (``flow_rgb.safetensors``); a resumed run keeps whichever of the two already exists."""
        fc, m = self.cfg.flow, self.cfg.model
        if (fc.epochs > 0 or not self.rgb_flow) and not (self.resume and (self.out / "flow.safetensors").is_file()):
            self._pretrain("flow", 0, fc.epochs, lambda: render_flow_pairs(fc, m.width, m.height, self.cfg.seed,
                                                                           self.cfg.data.thermal_norm))
        if self.rgb_flow and not (self.resume and (self.out / "flow_rgb.safetensors").is_file()):
            self._pretrain("flow_rgb", 2, fc.rgb_epochs,
                           lambda: render_flow_pairs(fc, m.width, m.height, self.cfg.seed, rgb_norm=self.norm.rgb))

    def _pretrain(self, name: str, seed_slot: int, epochs: int,
                  render: Callable[[], tuple[np.ndarray, np.ndarray, np.ndarray]]) -> None:
        """One encoder's flow pre-training (``epochs`` passes over ``render()``'s pairs) into ``<name>.safetensors``;
        its rows in ``metrics.csv`` have stage ``name``. Seeds: ``seed_slot`` (init), ``seed_slot + 1`` (order)."""
        fc, m = self.cfg.flow, self.cfg.model
        torch.manual_seed(_seed(self.cfg.seed, 0, seed_slot))
        encoder = FlowNetSEncoder(m.encoder.channels)
        if epochs > 0:
            t0 = time.perf_counter()
            data = render()
            zero = float(
                multiscale_epe(
                    [torch.zeros(len(data[1]), 2, *s) for s in _level_sizes(encoder, m)],
                    torch.from_numpy(data[1]),
                    torch.from_numpy(data[2]),
                )
            )

            def record(epoch: int, loss: float) -> None:
                if self.d.main:
                    self._append_metrics(
                        {
                            "stage": name,
                            "epoch": epoch,
                            "lr": fc.lr,
                            "train_loss": loss,
                            "zero_flow_loss": zero,
                            "wall_s": time.perf_counter() - t0,
                        }
                    )

            pretrain_encoder(encoder, m.encoder.channels, data, dataclasses.replace(fc, epochs=epochs),
                             _seed(self.cfg.seed, 0, seed_slot + 1), record)
        if self.d.main:
            _save_state(self.out / f"{name}.safetensors", encoder)
        if self.d.world > 1:
            dist.barrier()

    def teacher(self) -> None:
        model = self._new(teacher=True)
        ddp = self._wrap(model)
        sc, cfg = self.cfg.teacher, self.cfg
        warm = cfg.uncertainty.nll_warmup_epochs

        def loss(b: Batch, epoch: int) -> torch.Tensor:
            return odometry_loss(
                ddp(as_tensor(b.rgb, self.device), as_tensor(b.imu, self.device)),
                as_tensor(b.y_rgb, self.device),
                epoch >= warm,
                cfg,
            )

        model.train()
        self._epochs(
            "teacher",
            sc,
            {"teacher": model},
            list(model.parameters()),
            loss,
            self._odo_validate(model, True),
            self.dataset("train", True),
            corrupt_imu=True,
        )
        self._save_stage("teacher", model)

    def hallucination(self) -> None:
        if not variant(self.cfg.model.variant).halluc:
            raise ConfigError(f"variant {self.cfg.model.variant!r} has no hallucination encoder")
        teacher = self._new(teacher=True)
        self._load_stage("teacher", teacher)
        teacher.eval()
        _freeze(teacher, True)
        model: DeepTIO = self._new(teacher=False)
        ddp = self._wrap(model.halluc)
        kind = self.cfg.hallucination_loss

        def features(b: Batch) -> tuple[torch.Tensor, torch.Tensor]:
            th = as_tensor(b.thermal, self.device)
            pair6 = th.flatten(0, 1).repeat_interleave(3, dim=1)
            with torch.no_grad():
                a_v = teacher.visual_features(as_tensor(b.rgb, self.device)).flatten(0, 1)
            return ddp(pair6)[1], a_v

        def loss(b: Batch, epoch: int) -> torch.Tensor:
            return hallucination_loss(*features(b), kind)

        def validate(epoch: int) -> dict[str, float]:
            ds = self.dataset("val", True)
            cuts = spread(ds.all_cuts(), self.cfg.max_val_cuts)
            with torch.no_grad():
                vals = [
                    float(hallucination_loss(*features(ds.batch(cuts[i : i + 8], self.norm)), kind))
                    for i in range(0, len(cuts), 8)
                ]
            return {"val_halluc_loss": float(np.mean(vals))}

        model.train()
        self._epochs(
            "hallucination",
            self.cfg.hallucination,
            {"model": model},
            list(model.halluc.parameters()),
            loss,
            validate,
            self.dataset("train", True),
        )
        self._save_stage("hallucination", model)

    def _odometry_like(
        self, stage: str, init_from: str | None, sc: StageConfig, always_nll: bool, alternate: bool
    ) -> None:
        model: DeepTIO = self._new(teacher=False)
        if init_from:
            self._load_stage(init_from, model)
        _freeze(model.halluc, True)  # Ψ_H is never trained after its own stage
        if model.thermal is not None and not self.cfg.train_thermal_encoder:
            _freeze(model.thermal.encoder, True)
        if model.imu_skip is not None:
            if stage == "odometry":  # the prior is fitted once, then carried by the weights into finetune
                fit = fit_imu_skip(model.imu_skip, self.dataset("train", False), self.norm)
                if self.d.main:
                    print(f"imu prior (trimmed ridge on the training split): t {fit['t_rmse_m']:.4f} m, "
                          f"r {fit['r_rmse_deg']:.3f} deg per pair on {100 * fit['inliers']:.1f} % of the pairs",
                          flush=True)
            _freeze(model.imu_skip, True)
        params = [p for p in model.parameters() if p.requires_grad]
        ddp = self._wrap(model)
        cfg = self.cfg

        def before(epoch: int) -> None:
            if alternate:  # even epochs: fusion frozen, regressor trains; odd epochs: the reverse
                _freeze(model.fusion, epoch % 2 == 0)
                _freeze(model.regressor, epoch % 2 == 1)

        def loss(b: Batch, epoch: int) -> torch.Tensor:
            out = ddp(as_tensor(b.thermal, self.device), as_tensor(b.imu, self.device))
            return odometry_loss(
                out, as_tensor(b.y, self.device), always_nll or epoch >= cfg.uncertainty.nll_warmup_epochs, cfg
            )

        model.train()
        if model.halluc is not None:
            model.halluc.eval()
        self._epochs(
            stage,
            sc,
            {"model": model},
            params,
            loss,
            self._odo_validate(model, False),
            self.dataset("train", False),
            before,
            corrupt_imu=True,
        )
        self._save_stage(stage, model)

    def odometry(self) -> None:
        has_h = variant(self.cfg.model.variant).halluc
        self._odometry_like("odometry", "hallucination" if has_h else None, self.cfg.odometry, False, False)

    def finetune(self) -> None:
        self._odometry_like("finetune", "odometry", self.cfg.finetune, True, True)

    def package(self) -> dict[str, float]:
        """Recalibrate the covariance on the validation split (s* = ANEES/d) and write ``model/``."""
        model: DeepTIO = self._new(teacher=False)
        self._load_stage(self.cfg.package_from, model)
        e, cov = pose_errors(model, self.dataset("val", False), self.norm, False, self.device)
        before = calibration_metrics(e, cov)
        scale = before["anees_over_d"]
        after = calibration_metrics(e, cov * scale)
        teacher = None
        if (self.out / "teacher.safetensors").is_file():
            teacher = self._new(teacher=True)
            self._load_stage("teacher", teacher)
        if self.d.main:
            save_bundle(
                self.out / "model",
                BundleConfig(model=self.cfg.model, data=self.cfg.data, cov_scale=scale),
                model,
                self.norm,
                teacher,
            )
        dep = image_dependence(model, self.val_seqs, self.cfg.model, self.cfg.data, self.cfg.seed, self.norm,
                                       self.device, self.cfg.max_val_cuts)
        return {
            **{f"val_{k}": v for k, v in before.items()},
            "cov_scale": scale,
            "val_coverage95_calibrated": after["coverage95"],
            "val_shuffled_thermal_t_ratio": dep["t_ratio"],
            "val_shuffled_thermal_r_ratio": dep["r_ratio"],
        }


def _level_sizes(encoder: FlowNetSEncoder, m: ModelConfig) -> list[tuple[int, int]]:
    with torch.no_grad():
        return [
            tuple(p.shape[-2:]) for p in FlowHeads(m.encoder.channels)(encoder, torch.zeros(1, 6, m.height, m.width))
        ]


def _save_state(path: Path, module: nn.Module) -> None:
    with atomic.atomic_path(path) as tmp:
        save_file({k: v.contiguous() for k, v in module.state_dict().items()}, str(tmp))


def train(
    stage: str, cfg: TrainConfig, data: Path, out: Path, resume: bool = False, progress: bool = True
) -> dict[str, float] | None:
    """Run ``stage`` (or ``all``: every stage the variant needs, then packaging) into ``out``."""
    if stage != "all" and stage not in STAGES:
        raise ConfigError(f"unknown stage {stage!r}; choose from {list(STAGES) + ['all']}")
    run = Run(cfg, Path(data), Path(out), resume, progress=progress)
    try:
        if stage != "all":
            getattr(run, stage)()
            return None
        has_h = variant(cfg.model.variant).halluc
        for s in STAGES:
            if s in ("teacher", "hallucination") and not has_h:
                continue
            if s == "flow" and cfg.flow.epochs == 0 and not run.rgb_flow:
                continue
            if resume and s != "flow" and (run.out / f"{s}.safetensors").is_file():
                continue  # a resumed flow stage itself keeps each encoder it already has
            getattr(run, s)()
        return run.package()
    finally:
        if run.d.world > 1 and dist.is_initialized():
            dist.destroy_process_group()


def with_epochs(cfg: TrainConfig, epochs: int) -> TrainConfig:
    """Copy of ``cfg`` with every stage set to ``epochs`` epochs."""
    return dataclasses.replace(cfg, **{s: dataclasses.replace(getattr(cfg, s), epochs=epochs) for s in STAGES})
