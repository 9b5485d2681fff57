"""The PICO training loop under Hugging Face Accelerate, readable top to bottom.

One process or many (DDP; DeepSpeed ZeRO-2 through an accelerate config file). On a machine without CUDA
the Accelerator is built with ``cpu=True`` so that ``accelerate launch --multi_gpu --num_processes N`` runs N
real gloo ranks. Every rank validates its shard; predictions and per-sample losses are gathered without the
distributed sampler's duplicates; only the main process writes files and logs to MLflow.
"""

from __future__ import annotations

import json
import math
import os
import time
import warnings
from collections import defaultdict
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from accelerate import Accelerator, DistributedDataParallelKwargs
from accelerate.utils import DistributedType, set_seed
from torch.utils.data import DataLoader
from tqdm.auto import tqdm

from pico_dist.data.dataset import PICODataset, train_val_split
from pico_dist.data.digest import split_digest
from pico_dist.data.photometric import photometric_generator, prepare_images
from pico_dist.data.sampler import EpochShuffleSampler
from pico_dist.data.surgripe import SurgRIPESplit
from pico_dist.geometry.pose_encoding import predicted_pose
from pico_dist.io import atomic_link
from pico_dist.losses import LossConfig
from pico_dist.losses.total import NonFiniteLossError, compute_losses, per_sample_losses
from pico_dist.metrics import pose_metrics
from pico_dist.models import PICO
from pico_dist.tracking.client import Tracker
from pico_dist.tracking.facts import resolve_system_metrics, system_facts
from pico_dist.tracking.outbox import OUTBOX_DIRNAME
from pico_dist.tracking.run_names import run_name
from pico_dist.train.checkpoint import load_checkpoint, rng_state, save_checkpoint, set_rng_state
from pico_dist.train.config import JobConfig, flatten, save_config
from pico_dist.train.early_stopping import EarlyStopping
from pico_dist.train.model_state import check_model_state, load_model_state
from pico_dist.train.preflight import Preflight, clear_previous_run, preflight
from pico_dist.train.val_images import POSE_IMAGES_KEY, pose_images_due, validation_pose_grid
from pico_dist.train.wrapped import bare_model, model_state_dict


@dataclass
class TrainResult:
    output_dir: str
    world_size: int
    epochs_run: int
    best_epoch: int
    best_metric: float | None
    stopped_epoch: int | None
    monitor: str
    samples_per_s: float
    data_wait_fraction: float
    run_id: str | None = None
    history: list[dict[str, float]] = field(default_factory=list)
    # The final evaluation: {split_key: {"ours", "baseline"}} with the headline's crop boxes (box_source: detector,
    # the paper's protocol, or mask without a detector) and {split_key: {"ours"}} with the ground-truth mask boxes
    evaluation: dict[str, Any] = field(default_factory=dict)
    evaluation_mask: dict[str, Any] = field(default_factory=dict)
    box_source: str | None = None


# ---------------------------------------------------------------- building blocks


def resolve_mixed_precision(requested: str, cuda: bool) -> str:
    """``auto``: bf16 on a GPU that has it, else no. On a CPU, ``bf16`` runs under CPU autocast when the CPU has
    native bf16 (AVX512-BF16 / AMX; faster steps); a CPU without it trains in fp32, with a warning
    (the same config then runs anywhere, only slower). fp16 is GPU-only."""
    if requested == "auto":
        return "bf16" if cuda and torch.cuda.is_bf16_supported() else "no"
    if not cuda and requested == "fp16":
        raise ValueError("train.precision.mixed_precision=fp16 needs a GPU; use bf16 (CPUs with AVX512-BF16/AMX) or no")
    if not cuda and requested == "bf16" and not torch.cpu._is_avx512_bf16_supported():
        warnings.warn(
            "train.precision.mixed_precision=bf16: this CPU has no native bf16 (AVX512-BF16); training in fp32",
            stacklevel=2,
        )
        return "no"
    return requested


def default_run_name(cfg: JobConfig) -> str:
    """The MLflow run name of ``cfg``: ``tracking.run_name`` when set, else
    `pico_dist.tracking.run_names.run_name` of its preset, tool, encoder and seed (``full-LND-resnet18-s0``)."""
    if cfg.tracking.run_name:
        return cfg.tracking.run_name
    return run_name(cfg.loss.preset, cfg.data.tool, cfg.model.encoder, cfg.train.seed)


def build_accelerator(cfg: JobConfig, loss_cfg: LossConfig) -> Accelerator:
    """CPU (gloo) when no GPU is present; mixed precision as `resolve_mixed_precision` says."""
    cuda = torch.cuda.is_available()
    mp = resolve_mixed_precision(cfg.train.precision.mixed_precision, cuda)
    # Heads that no active term reads get no gradient: DDP must then be told to expect unused parameters.
    active = set(loss_cfg.active)
    seg_used = bool(active & {"seg", "projection", "projection_soft"})
    uses_all_heads = seg_used and "depth" in active
    ddp = DistributedDataParallelKwargs(find_unused_parameters=not uses_all_heads)
    # `accelerate launch --use_deepspeed` on a CPU: DeepSpeed's CPU accelerator, and no cpu=True (which would
    # silently replace DeepSpeed by MULTI_CPU); one process only (docs/design/stack.md).
    deepspeed = os.environ.get("ACCELERATE_USE_DEEPSPEED", "false").lower() == "true"
    if deepspeed and not cuda:
        if int(os.environ.get("WORLD_SIZE", "1")) > 1:
            raise ValueError("DeepSpeed on a CPU runs one process only (--num_processes 1); use DDP for more ranks")
        os.environ.setdefault("DS_ACCELERATOR", "cpu")
    return Accelerator(
        cpu=not cuda and not deepspeed,
        mixed_precision=mp,
        gradient_accumulation_steps=cfg.train.grad_accum_steps,
        kwargs_handlers=[ddp],
    )


def build_datasets(cfg: JobConfig) -> tuple[SurgRIPESplit, PICODataset, PICODataset]:
    """TRAIN split 90:10 (seeded) into train/val datasets; augmentation on train only."""
    d = cfg.data
    split = SurgRIPESplit(d.root, d.tool, d.train_split)
    n = len(split) if d.max_frames is None else min(d.max_frames, len(split))
    train_idx, val_idx = train_val_split(n, d.val_fraction, d.split_seed)
    if not val_idx:
        raise ValueError(f"{split.dir}: {n} frames leave no validation frame with val_fraction={d.val_fraction}")
    train_ds = PICODataset(split, train_idx, d, d.cache_dir, train=True, normalise=False)  # uint8 images
    val_ds = PICODataset(split, val_idx, d, d.cache_dir, train=False)
    return split, train_ds, val_ds


def build_model(cfg: JobConfig, train_ds: PICODataset | None = None) -> PICO:
    """The network; with ``model.rotation_init=mean`` its rotation head starts at the mean rotation target of
    ``train_ds`` (camera or allocentric, as the crops say)."""
    m = cfg.model
    model = PICO(m.encoder, m.encoder_weights, m.rotation)
    if m.rotation_init == "mean":
        if train_ds is None:
            raise ValueError("model.rotation_init=mean needs the training set")
        model.pose.init_rotation(torch.from_numpy(train_ds.mean_rotation_target()).float())
    return model


def build_scheduler(optimizer: torch.optim.Optimizer, cfg: JobConfig) -> torch.optim.lr_scheduler.LambdaLR:
    """Per-epoch schedule: linear warm-up, then constant / cosine / step decay."""
    s, epochs = cfg.train.schedule, cfg.train.epochs

    def factor(epoch: int) -> float:
        if epoch < s.warmup_epochs:
            return (epoch + 1) / (s.warmup_epochs + 1)
        if s.name == "cosine":
            span = max(1, epochs - s.warmup_epochs)
            return 0.5 * (1 + math.cos(math.pi * min(1.0, (epoch - s.warmup_epochs) / span)))
        if s.name == "step":
            return s.gamma ** ((epoch - s.warmup_epochs) // s.step_epochs)
        return 1.0

    return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)


# ---------------------------------------------------------------- one step, one epoch, one validation


def model_input(batch: dict, channels_last: bool = False) -> torch.Tensor:
    """The batch's images (B,3,S,S), in channels-last memory order when asked (faster convolutions on CPUs and
    tensor cores; the values are the same)."""
    x = batch["image"]
    return x.contiguous(memory_format=torch.channels_last) if channels_last else x


def _forward(model: torch.nn.Module, batch: dict, loss_cfg: LossConfig, channels_last: bool) -> dict:
    """The training forward; diverged weights (NaN/inf outputs, which the rotation head's SVD refuses) end the run
    as a `NonFiniteLossError`, as a non-finite loss does."""
    try:
        return model(model_input(batch, channels_last), decoder=loss_cfg.needs_decoder)
    except torch.linalg.LinAlgError as e:
        raise NonFiniteLossError(
            f"the network's outputs are not finite (diverged weights? lower train.optimizer.lr): {e}"
        ) from e


def training_step(
    model: torch.nn.Module,
    batch: dict,
    optimizer: torch.optim.Optimizer,
    loss_cfg: LossConfig,
    accelerator: Accelerator,
    clip_grad_norm: float | None = None,
    channels_last: bool = False,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Forward, the weighted loss, backward (accumulated), optional clipping, optimiser step."""
    with accelerator.accumulate(model):
        out = _forward(model, batch, loss_cfg, channels_last)
        total, terms = compute_losses(out, batch, loss_cfg)
        accelerator.backward(total)
        if clip_grad_norm and accelerator.sync_gradients:
            accelerator.clip_grad_norm_(model.parameters(), clip_grad_norm)
        optimizer.step()
        optimizer.zero_grad(set_to_none=True)
    return total.detach(), {k: v.detach() for k, v in terms.items()}


def train_one_epoch(model, loader, optimizer, loss_cfg, accelerator, cfg: JobConfig, epoch: int) -> dict[str, float]:
    """Mean loss terms over the epoch (all ranks), samples/s and the share of time spent waiting for data."""
    model.train()
    sums: dict[str, torch.Tensor] = defaultdict(lambda: torch.zeros((), device=accelerator.device))
    count = torch.zeros((), device=accelerator.device)
    steps = len(loader) if cfg.train.max_steps_per_epoch is None else min(len(loader), cfg.train.max_steps_per_epoch)
    bar = tqdm(total=steps, desc=f"epoch {epoch}", disable=not accelerator.is_local_main_process, leave=False)
    wait_s, start = 0.0, time.perf_counter()
    aug = cfg.data.augment  # normalisation and photometric augmentation run on the batch, on the training device
    photo = photometric_generator(cfg.train.seed, epoch, accelerator.process_index, accelerator.device)
    clip, channels_last = cfg.train.optimizer.clip_grad_norm, cfg.train.precision.channels_last
    it = iter(loader)
    for _ in range(steps):
        t0 = time.perf_counter()
        batch = next(it)
        wait_s += time.perf_counter() - t0
        batch = {**batch, "image": prepare_images(batch["image"], aug, photo)}
        total, terms = training_step(model, batch, optimizer, loss_cfg, accelerator, clip, channels_last)
        b = batch["image"].shape[0]
        sums["loss"] += total * b
        for k, v in terms.items():
            sums[k] += v * b
        count += b
        bar.set_postfix(loss=f"{total.item():.3f}")
        bar.update()
    bar.close()
    elapsed = time.perf_counter() - start
    keys = sorted(sums)
    reduced = accelerator.reduce(torch.stack([sums[k] for k in keys] + [count]), reduction="sum")
    n = reduced[-1].clamp_min(1)
    logs = {f"train/{k}": (reduced[i] / n).item() for i, k in enumerate(keys)}
    logs["perf/samples_per_s"] = n.item() / elapsed
    logs["perf/data_wait_fraction"] = wait_s / elapsed
    return logs


@torch.no_grad()
def validate(
    model, loader, loss_cfg: LossConfig, accelerator: Accelerator, split: SurgRIPESplit, channels_last: bool = False
) -> dict[str, float]:
    """Per-sample losses and poses gathered across ranks (no duplicates), then the official metrics."""
    model.eval()
    parts: dict[str, list[torch.Tensor]] = defaultdict(list)
    for batch in loader:
        out = model(model_input(batch, channels_last), decoder=loss_cfg.needs_decoder)
        record = {f"loss/{k}": v for k, v in per_sample_losses(out, batch, loss_cfg).items()}
        record["P_pred"] = predicted_pose({k: v.float() for k, v in out.items()}, batch)
        record["P_gt"] = batch["pose"]
        for k, v in accelerator.gather_for_metrics(record).items():
            parts[k].append(v.float().cpu())
    cat = {k: torch.cat(v) for k, v in parts.items()}
    logs = {f"val/{k.removeprefix('loss/')}": v.mean().item() for k, v in cat.items() if k.startswith("loss/")}
    weights = loss_cfg.resolved_weights
    logs["val/loss"] = sum(weights[k.removeprefix("val/")] * v for k, v in logs.items())
    metrics = pose_metrics(
        cat["P_pred"].double().numpy(),
        cat["P_gt"].double().numpy(),
        loader.dataset.model_points.double().numpy(),
        split.diameter_mm,
        split.K,
        split.symmetries,
    )
    logs.update({f"val/{k}": v for k, v in metrics.as_dict().items()})
    return logs


# ---------------------------------------------------------------- checkpoints


def checkpoint_payload(
    accelerator, model_state, optimizer, scheduler, cfg, epoch, stopper, history, run_id
) -> dict[str, Any]:
    """Everything a resume needs (main process). Under DeepSpeed the optimiser state is sharded: it lives in
    ``last_state/`` (``accelerator.save_state``) and the payload keeps the full model weights only."""
    sharded = accelerator.distributed_type == DistributedType.DEEPSPEED
    return {
        "model": model_state,
        "optimizer": None if sharded else optimizer.state_dict(),
        "scheduler": scheduler.state_dict(),
        "epoch": epoch,
        "rng": rng_state(),
        "config": cfg.to_dict(),
        "metric": {"name": cfg.train.early_stopping.monitor, "value": stopper.best, "best_epoch": stopper.best_epoch},
        "early_stopping": stopper.state_dict(),
        "history": history,
        "mlflow_run_id": run_id,
    }


# ---------------------------------------------------------------- the run


@dataclass
class EpochEnd:
    """What an ``on_epoch_end`` callback (a sweep trial) receives after each epoch, on every rank, once the
    epoch's checkpoints are written: ``logs`` the epoch's metrics (``train/*``, ``val/*``, ``lr``, ``perf/*``),
    ``improved`` whether the monitored value improved, ``checkpoint_dir`` holding ``last.pt`` (and ``best.pt``,
    ``last_state/`` under DeepSpeed; written by the main process), ``stopping`` whether early stopping ends the run
    after this epoch (all ranks agree)."""

    epoch: int
    logs: dict[str, float]
    improved: bool
    checkpoint_dir: Path
    is_main_process: bool
    stopping: bool


EpochCallback = Callable[[EpochEnd], None]


@dataclass
class _Run:
    """The state of one training run, built by `_setup`."""

    accelerator: Accelerator
    model: torch.nn.Module
    optimizer: torch.optim.Optimizer
    scheduler: torch.optim.lr_scheduler.LambdaLR
    sampler: EpochShuffleSampler
    train_loader: DataLoader
    val_loader: DataLoader
    split: SurgRIPESplit
    stopper: EarlyStopping
    tracker: Tracker
    out_dir: Path
    ckpt_dir: Path
    history: list[dict[str, float]] = field(default_factory=list)
    start_epoch: int = 0


def train(
    cfg: JobConfig, on_epoch_end: EpochCallback | None = None, overwrite: bool = False, checked: Preflight | None = None
) -> TrainResult:
    """Train, checkpoint and early-stop as ``cfg`` says, then evaluate on the test splits (main process).

    ``on_epoch_end`` is called on every rank after each epoch (a sweep reports to Ray Tune from it). A new run
    (``train.output.resume=none``) into a ``train.output.dir`` holding a previous one fails unless ``overwrite``
    (`refuse_previous_run`). ``checked``: what this process's `preflight` of ``cfg`` found (``train.py`` runs it
    before it loads torch), so that it is not run twice; None runs it here."""
    run = _setup(cfg, overwrite, checked)
    try:
        _epochs(cfg, run, on_epoch_end)
    except BaseException as e:  # a NaN loss, a bad batch, an interrupt: the MLflow run says FAILED and why
        run.tracker.fail(e)
        raise
    accelerator = run.accelerator
    accelerator.wait_for_everyone()
    result = _result(cfg, run)
    if accelerator.is_main_process:
        _finish(cfg, result, run.tracker, run.out_dir, run.ckpt_dir, accelerator.device)
    accelerator.wait_for_everyone()
    accelerator.end_training()
    return result


def _epochs(cfg: JobConfig, run: _Run, on_epoch_end: EpochCallback | None) -> None:
    """The epochs from ``run.start_epoch``: train, validate, schedule, checkpoint, report, stop early."""
    loss_cfg, accelerator = cfg.loss, run.accelerator
    for epoch in range(run.start_epoch, cfg.train.epochs):
        set_seed(cfg.train.seed + epoch)  # the epoch's shuffling and augmentation do not depend on a resume
        run.sampler.set_epoch(epoch)
        logs = train_one_epoch(run.model, run.train_loader, run.optimizer, loss_cfg, accelerator, cfg, epoch)
        channels_last = cfg.train.precision.channels_last
        logs.update(validate(run.model, run.val_loader, loss_cfg, accelerator, run.split, channels_last))
        logs["lr"] = run.optimizer.param_groups[0]["lr"]
        run.scheduler.step()
        monitor = cfg.train.early_stopping.monitor
        if monitor not in logs:
            raise KeyError(
                f"train.early_stopping.monitor={monitor!r} is not a logged value; choose one of {sorted(logs)}"
            )
        improved = run.stopper.step(logs[monitor], epoch)
        run.history.append({**logs, "epoch": epoch})
        _save_epoch(run, cfg, epoch, logs, improved)
        if accelerator.is_main_process and pose_images_due(cfg.tracking.pose_images_every, epoch, cfg.train.epochs):
            _log_pose_images(cfg, run, epoch)
        stop = torch.tensor(float(run.stopper.should_stop), device=accelerator.device)
        stopping = accelerator.reduce(stop, reduction="max").item() > 0  # all ranks agree
        if on_epoch_end is not None:
            on_epoch_end(EpochEnd(epoch, logs, improved, run.ckpt_dir, accelerator.is_main_process, stopping))
        if stopping:
            accelerator.print(f"early stop at epoch {epoch}: best epoch {run.stopper.best_epoch}")
            break


def _setup(cfg: JobConfig, overwrite: bool = False, checked: Preflight | None = None) -> _Run:
    """Accelerator, data, model, optimiser, schedule, early stopping; the resumed state; the MLflow run."""
    if checked is None:  # before anything is written (every rank checks, so none hangs)
        checked = preflight(cfg, overwrite)
    previous, uri = checked.previous_outputs, checked.tracking_uri
    accelerator = build_accelerator(cfg, cfg.loss)
    if cfg.eval.at_end and cfg.eval.box_source == "detector" and cfg.eval.detector:
        from pico_dist.detect.detector import load_detector

        load_detector(cfg.eval.detector)  # a wrong eval.detector fails now, not after the epochs
    resume = checked.resume
    ckpt = None
    if resume is not None:
        ckpt = load_checkpoint(resume)  # a checkpoint of another encoder fails now, in one line
        check_model_state(resume, ckpt["model"], None, cfg.model.encoder, cfg.model.rotation, "this run's config")
    if previous and accelerator.is_main_process:
        clear_previous_run(previous)
    accelerator.wait_for_everyone()
    set_seed(cfg.train.seed)
    split, train_ds, val_ds = build_datasets(cfg)
    # Workers are re-created each epoch (not persistent) so that their seeds follow the epoch's seed.
    workers = cfg.data.num_workers
    sampler = EpochShuffleSampler(len(train_ds), cfg.train.seed)
    train_loader = DataLoader(train_ds, batch_size=cfg.train.batch_size, sampler=sampler, num_workers=workers)
    val_loader = DataLoader(val_ds, batch_size=cfg.train.batch_size, shuffle=False, num_workers=workers)
    model = build_model(cfg, train_ds)
    if cfg.train.sync_batchnorm and accelerator.num_processes > 1 and torch.cuda.is_available():
        model = torch.nn.SyncBatchNorm.convert_sync_batchnorm(model)
    if cfg.train.precision.channels_last:
        model = model.to(memory_format=torch.channels_last)
    opt = cfg.train.optimizer
    optimizer = torch.optim.Adam(model.parameters(), lr=opt.lr, weight_decay=opt.weight_decay)
    scheduler = build_scheduler(optimizer, cfg)  # stepped per epoch, so not prepared
    model, optimizer, train_loader, val_loader = accelerator.prepare(model, optimizer, train_loader, val_loader)
    es = cfg.train.early_stopping
    stopper = EarlyStopping(es.patience, es.mode, es.min_delta)
    out_dir = Path(cfg.train.output.dir)
    run = _Run(
        accelerator, model, optimizer, scheduler, sampler, train_loader, val_loader, split, stopper,
        Tracker(False), out_dir, out_dir / "checkpoints",
    )  # fmt: skip
    run_id = _resume(cfg, run, resume, ckpt)
    tracking = accelerator.is_main_process and cfg.tracking.enabled
    run.tracker = Tracker(  # a resumed run continues its MLflow run
        tracking,
        uri,
        cfg.tracking.experiment,
        default_run_name(cfg),
        run_id,
        cfg.tracking.parent_run_id,
        resolve_system_metrics(cfg.tracking.system_metrics, accelerator.device.type == "cuda") if tracking else None,
        cfg.tracking.system_metrics_interval_s,
        outbox_dir=out_dir / OUTBOX_DIRNAME,  # what the server does not get by the end: `pico-dist tracking replay`
    )
    if accelerator.is_main_process:
        _start_tracking(cfg, run, resumed=run_id is not None)
        accelerator.print(
            f"world size {accelerator.num_processes} ({accelerator.distributed_type}), device {accelerator.device}, "
            f"{len(train_ds)} train / {len(val_ds)} val frames, preset {cfg.loss.preset}"
        )
    return run


def _resume(cfg: JobConfig, run: _Run, resume: Path | None, ckpt: dict[str, Any] | None) -> str | None:
    """Load ``train.output.resume``'s checkpoint (``ckpt``, read from ``resume``) into ``run`` (model, optimiser,
    schedule, early stopping, history, RNG); returns the MLflow run id it was logging to (None when starting fresh)."""
    if resume is None or ckpt is None:
        return None
    if ckpt["optimizer"] is None:  # DeepSpeed: sharded model/optimizer state saved by accelerate
        run.accelerator.load_state(str(resume.parent / "last_state"))
    else:
        m = cfg.model
        model = bare_model(run.accelerator, run.model)
        load_model_state(resume, ckpt["model"], model, m.encoder, m.rotation, "this run's config")
        run.optimizer.load_state_dict(ckpt["optimizer"])
    run.scheduler.load_state_dict(ckpt["scheduler"])
    run.stopper.load_state_dict(ckpt["early_stopping"])
    run.history = list(ckpt["history"])
    set_rng_state(ckpt["rng"])
    run.start_epoch = ckpt["epoch"] + 1
    run.accelerator.print(f"resumed from {resume} at epoch {run.start_epoch}")
    return ckpt.get("mlflow_run_id")


def _start_tracking(cfg: JobConfig, run: _Run, resumed: bool) -> None:
    """Main process: the resolved config file, params (a new run) or a resume tag, tags, the config artifact."""
    acc = run.accelerator
    run.out_dir.mkdir(parents=True, exist_ok=True)
    save_config(cfg, run.out_dir / "config.yaml")
    facts = system_facts(acc.num_processes, str(acc.device), acc.mixed_precision, str(acc.distributed_type))
    if resumed:  # MLflow params are immutable: a resumed run keeps those it started with
        run.tracker.set_tags({"resumed_at_epoch": run.start_epoch})
    else:
        run.tracker.log_params(flatten(cfg.to_dict()))
    tags = {"preset": cfg.loss.preset, "tool": cfg.data.tool, "encoder": cfg.model.encoder, "seed": cfg.train.seed}
    if run.tracker.enabled:  # the TRAIN split as the run's training input; its digest tells the data apart
        d = cfg.data
        n = len(run.split) if d.max_frames is None else min(d.max_frames, len(run.split))
        tags["data_digest"] = digest = split_digest(run.split, n)
        input_tags = {"frames": n, "val_fraction": d.val_fraction, "split_seed": d.split_seed}
        run.tracker.log_dataset(f"{d.tool}/{d.train_split}", digest, d.root, "training", input_tags)
    run.tracker.set_tags({**tags, **facts, **cfg.tracking.tags})
    run.tracker.log_artifact(run.out_dir / "config.yaml")


def _log_pose_images(cfg: JobConfig, run: _Run, epoch: int) -> None:
    """Main process: the first validation crops with the predicted and true axes, as the run's image at ``epoch``."""
    if run.tracker.enabled:
        model, count = bare_model(run.accelerator, run.model), cfg.tracking.pose_images_count
        val_ds = run.val_loader.dataset
        assert isinstance(val_ds, PICODataset)  # the loader `_setup` built on `build_datasets`' val set
        assert isinstance(model, PICO)  # the model `_setup` prepared
        grid = validation_pose_grid(model, val_ds, count, run.accelerator.device)
        run.tracker.log_image(grid, POSE_IMAGES_KEY, epoch)


def _save_epoch(run: _Run, cfg: JobConfig, epoch: int, logs: dict[str, float], improved: bool) -> None:
    """Checkpoints (``last``, and ``best`` on improvement), the epoch's metrics and history (main process)."""
    acc = run.accelerator
    acc.wait_for_everyone()
    if acc.distributed_type == DistributedType.DEEPSPEED:
        acc.save_state(str(run.ckpt_dir / "last_state"))  # collective: every rank writes its shard
    model_state = model_state_dict(acc, run.model)  # collective under ZeRO: every rank takes part
    if acc.is_main_process:
        payload = checkpoint_payload(
            acc, model_state, run.optimizer, run.scheduler, cfg, epoch, run.stopper, run.history, run.tracker.run_id
        )
        save_checkpoint(run.ckpt_dir / "last.pt", payload)
        if improved:  # the same payload: a second name, not a second copy (checkpoints are 10^8 bytes)
            atomic_link(run.ckpt_dir / "last.pt", run.ckpt_dir / "best.pt")
        run.tracker.log_metrics(logs, step=epoch)
        (run.out_dir / "history.json").write_text(json.dumps(run.history, indent=1))
        stopper = run.stopper
        acc.print(
            f"epoch {epoch}: train/loss {logs['train/loss']:.4f} val/loss {logs['val/loss']:.4f} "
            f"val/trans {logs['val/trans_error_mm']:.2f} mm val/rot {logs['val/rot_error_deg']:.2f} deg"
            + (" (best)" if improved else f" ({stopper.stale}/{stopper.patience} without improvement)")
        )
    acc.wait_for_everyone()  # every rank sees the checkpoint files before `on_epoch_end`


def _result(cfg: JobConfig, run: _Run) -> TrainResult:
    h = run.history
    return TrainResult(
        output_dir=str(run.out_dir),
        world_size=run.accelerator.num_processes,
        epochs_run=len(h),
        best_epoch=run.stopper.best_epoch,
        best_metric=run.stopper.best,
        stopped_epoch=run.stopper.stopped_epoch,
        monitor=cfg.train.early_stopping.monitor,
        samples_per_s=float(np.mean([e["perf/samples_per_s"] for e in h])) if h else 0.0,
        data_wait_fraction=float(np.mean([e["perf/data_wait_fraction"] for e in h])) if h else 0.0,
        run_id=run.tracker.run_id,
        history=h,
    )


def _finish(cfg: JobConfig, result: TrainResult, tracker: Tracker, out_dir: Path, ckpt_dir: Path, device) -> None:
    """Main process: curves, the final evaluation on the test splits, summary, artifacts; the run ends FAILED when
    one of them fails."""
    status = "FINISHED"
    try:
        _log_training_curves(result, tracker, out_dir)
        tracker.set_tags({"best_epoch": result.best_epoch, "stopped_epoch": result.stopped_epoch})
        best = ckpt_dir / f"{cfg.eval.checkpoint}.pt"
        if cfg.eval.at_end and best.is_file():
            _final_evaluation(cfg, result, tracker, best, out_dir / "eval", device)
        if best.is_file():  # the checkpoint's location always; the file itself when asked (sweeps keep it local)
            tracker.set_tags({"best_checkpoint": str(best.resolve())})
            if cfg.tracking.log_checkpoint:
                tracker.log_artifact(best, "checkpoints")
    except BaseException:
        status = "FAILED"
        raise
    finally:
        _end_run(result, tracker, out_dir, status)


def _log_training_curves(result: TrainResult, tracker: Tracker, out_dir: Path) -> None:
    """The losses and validation metrics over the epochs, as ``training_curves.png`` (logged under ``plots``)."""
    from pico_dist.reports.plots import training_curves_plot

    if result.history:
        series: dict[str, list[float]] = {
            k: [h[k] for h in result.history]
            for k in ("train/loss", "val/loss", "val/trans_error_mm", "val/rot_error_deg", "val/add_10")
            if k in result.history[0]
        }
        tracker.log_artifact(training_curves_plot(series, out_dir / "training_curves.png"), "plots")


def _final_evaluation(
    cfg: JobConfig, result: TrainResult, tracker: Tracker, checkpoint: Path, eval_dir: Path, device
) -> None:
    """`evaluate_checkpoint` of ``checkpoint`` on ``eval.splits`` into ``result``, its metrics and files logged,
    each evaluated split as an evaluation input of the run."""
    from pico_dist.train.evaluate import evaluate_checkpoint

    report = evaluate_checkpoint(
        checkpoint,
        cfg.data.root,
        cfg.data.tool,
        cfg.eval.splits,
        eval_dir,
        device=device,
        box_source=cfg.eval.box_source,
        detector=cfg.eval.detector,
        cache_dir=cfg.data.cache_dir,
    )
    result.evaluation, result.evaluation_mask = report.summary(), report.summary_mask()
    result.box_source = report.box_source
    if report.markdown:
        print(report.markdown)
    tracker.set_tags({"eval.box_source": report.box_source})
    tracker.log_metrics(report.flat_metrics(), step=result.epochs_run)
    for s in report.splits:  # each evaluated split as an evaluation input
        test = SurgRIPESplit(cfg.data.root, cfg.data.tool, s.split)
        name = f"{cfg.data.tool}/{s.split}"
        tracker.log_dataset(name, split_digest(test), cfg.data.root, "evaluation", {"frames": len(test)})
    for path in report.files():
        tracker.log_artifact(path, "results")


def _end_run(result: TrainResult, tracker: Tracker, out_dir: Path, status: str) -> None:
    """``summary.json`` written and logged with ``history.json``, the run ended with ``status``, then its links."""
    (out_dir / "summary.json").write_text(
        json.dumps({k: v for k, v in asdict(result).items() if k != "history"}, indent=2, default=str)
    )
    tracker.log_artifact(out_dir / "summary.json")
    tracker.log_artifact(out_dir / "history.json")
    links = tracker.browse_lines()
    tracker.end(status)
    for line in links:
        print(line)
