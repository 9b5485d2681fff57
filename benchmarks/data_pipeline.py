"""Benchmark of the data pipeline, written as JSON: can one loader worker feed the network?

- synthetic generation: frames/s with 1 and with 2 worker processes (and the implied time for 1,000 frames);
- the Dataset from the files (PNG decoding; the frame cache off): samples/s with a cold and a warm pseudo-depth cache;
- the frame cache: the time to build it once, then samples/s per loader worker for 224 px crops with the training
  augmentation on (box jitter and roll in the worker; the batched photometric part timed separately, on the
  training device), in-process (items + collation into batches) and through a DataLoader with one worker;
- the item's own cost, by the CPU time of the thread that made it, in this process and inside the DataLoader's worker;
- the model's consumption rate: samples/s of a training step of the paper's network (ResNet-50, 224 px, batch 8,
  preset ``full``) on the same device, so that the two rates stand side by side.
Goal: at least 400 samples/s per loader worker, judged both per wall-clock second and per CPU second of the worker
(on a shared machine a worker gets only a share of a core: ``load_average`` is recorded). Ratios within a run are
what to compare; absolute numbers depend on the machine.

    python benchmarks/data_pipeline.py [--frames 200] [--device cpu|cuda] [--out benchmarks/results/data_pipeline.json]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import psutil
import torch
from _results import write_result
from torch.utils.data import DataLoader, default_collate
from tqdm.auto import tqdm

from pico_dist.data.config import AugmentConfig, DataConfig, FrameCacheConfig
from pico_dist.data.dataset import PICODataset
from pico_dist.data.photometric import photometric_generator, prepare_images
from pico_dist.data.surgripe import SurgRIPESplit
from pico_dist.synth.generator import generate_dataset

GOAL_SAMPLES_PER_S_PER_WORKER = 400.0
#: The augmentation of the measurement: photometric (batched), box jitter and roll (in the worker).
AUGMENT = AugmentConfig(photometric=True, box_shift=0.1, box_scale=0.15, roll_deg=30.0)
BATCH = 8


def time_generation(out: Path, frames: int, workers: int) -> float:
    start = time.perf_counter()
    generate_dataset(
        out, tools=("LND",), counts={"TRAIN": frames, "TEST": 0, "TEST_OCC": 0}, workers=workers, progress=False
    )
    return time.perf_counter() - start


def dataset(root: Path, cache: Path, cached: bool, augment: AugmentConfig = AugmentConfig()) -> PICODataset:
    """As the training loop builds its training set (uint8 images, normalised on the device) when augmenting."""
    cfg = DataConfig(image_size=224, augment=augment, frame_cache=FrameCacheConfig(enabled=cached))
    split = SurgRIPESplit(root, "LND", "TRAIN")
    return PICODataset(split, config=cfg, cache_dir=cache, train=augment.any, normalise=not augment.any)


def rates(batch_seconds: list[float]) -> dict[str, float]:
    """Samples/s of full batches: the mean, the median batch, and the fastest tenth's (p10 time): on a shared machine
    the fastest batches are those during which the process had its core."""
    t = np.asarray(batch_seconds)
    r = {"mean": BATCH / t.mean(), "median": BATCH / np.median(t), "fastest_tenth": BATCH / np.quantile(t, 0.1)}
    return {k: float(v) for k, v in r.items()}


def per_sample(ds: PICODataset, passes: int = 1, desc: str = "") -> tuple[float, float, dict[str, float]]:
    """Items one after another, collated into batches of BATCH, as one loader worker does: (wall seconds and CPU
    seconds of this process per sample, the `rates` of full batches)."""
    n, start, cpu, batches = 0, time.perf_counter(), time.process_time(), []
    for _ in tqdm(range(passes), desc=desc, leave=False):
        for b in range(0, len(ds) - BATCH + 1, BATCH):
            t0 = time.perf_counter()
            default_collate([ds[i] for i in range(b, b + BATCH)])
            batches.append(time.perf_counter() - t0)
            n += BATCH
    return (time.perf_counter() - start) / n, (time.process_time() - cpu) / n, rates(batches)


def seconds_per_sample(ds: PICODataset, passes: int = 1, desc: str = "") -> float:
    return per_sample(ds, passes, desc)[0]


def _children_cpu_s() -> float:
    return sum(sum(c.cpu_times()[:2]) for c in psutil.Process().children())


def loader_samples_per_s(ds: PICODataset, passes: int) -> tuple[float, float, dict[str, float]]:
    """Through a DataLoader with one worker process (what a training run sees, shared memory included): (samples
    per wall second, samples per CPU second of the worker, the `rates` of the batches' arrivals)."""
    loader = DataLoader(ds, batch_size=BATCH, num_workers=1, persistent_workers=True, drop_last=True)
    next(iter(loader))  # the worker's start
    n, start, cpu, gaps = 0, time.perf_counter(), _children_cpu_s(), []
    for _ in range(passes):
        t0 = time.perf_counter()
        for batch in loader:
            n += len(batch["name"])
            gaps.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
        gaps.pop(0)  # the first batch of a pass includes the epoch's start
    return n / (time.perf_counter() - start), n / (_children_cpu_s() - cpu), rates(gaps)


class ThreadTimed(torch.utils.data.Dataset):
    """``ds`` whose items carry ``item_thread_s``: the CPU seconds of the thread that made them (`time.thread_time`),
    so that an item's own cost in a DataLoader worker can be told from the rest of the worker's work."""

    def __init__(self, ds: PICODataset) -> None:
        self.ds = ds

    def __len__(self) -> int:
        return len(self.ds)

    def __getitem__(self, i: int) -> dict:
        start = time.thread_time()
        item = self.ds[i]
        item["item_thread_s"] = torch.tensor(time.thread_time() - start)
        return item


def item_thread_cpu_ms(ds: PICODataset, passes: int) -> dict[str, float]:
    """Mean thread CPU ms of one item made in this process and made inside a one-worker DataLoader."""
    timed = ThreadTimed(ds)
    here = [float(timed[i]["item_thread_s"]) for _ in range(passes) for i in range(len(ds))]
    loader = DataLoader(timed, batch_size=BATCH, num_workers=1, drop_last=True)
    there = [float(t) for _ in range(passes) for batch in loader for t in batch["item_thread_s"]]
    return {"in_process": 1e3 * float(np.mean(here)), "in_dataloader_worker": 1e3 * float(np.mean(there))}


def photometric_ms_per_batch(ds: PICODataset, device: torch.device, repeats: int = 20) -> float:
    """The batched part on the training device: uint8 images -> photometric augmentation -> normalised."""
    images = torch.stack([ds[i]["image"] for i in range(BATCH)]).to(device)
    gen = photometric_generator(0, 0, 0, device)
    prepare_images(images, AUGMENT, gen)  # warm-up
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    sync()
    start = time.perf_counter()
    for _ in range(repeats):
        prepare_images(images, AUGMENT, gen)
    sync()
    return (time.perf_counter() - start) / repeats * 1e3


def model_samples_per_s(ds: PICODataset, device: torch.device, steps: int) -> dict:
    """Training steps (forward, the `full` losses, backward, Adam) of ResNet-50 at 224 px, batch 8, on ``device``
    (bf16 autocast where the device has it)."""
    from pico_dist.losses import LossConfig
    from pico_dist.losses.total import compute_losses
    from pico_dist.models import PICO

    items = default_collate([ds[i] for i in range(BATCH)])
    batch = {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in items.items()}
    batch["image"] = prepare_images(batch["image"])
    model = PICO("resnet50").to(device).train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    loss_cfg = LossConfig(preset="full")
    bf16 = torch.cuda.is_bf16_supported() if device.type == "cuda" else torch.cpu._is_avx512_bf16_supported()
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)

    def step() -> None:
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
            out = model(batch["image"])
            total, _ = compute_losses(out, batch, loss_cfg)
        total.backward()
        opt.step()
        opt.zero_grad(set_to_none=True)

    step()  # warm-up
    sync()
    start = time.perf_counter()
    for _ in range(steps):
        step()
    sync()
    return {"samples_per_s": BATCH * steps / (time.perf_counter() - start), "bf16": bf16, "steps": steps}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--model-steps", type=int, default=None, help="default: 2 on a CPU, 20 on a GPU")
    parser.add_argument("--out", default="benchmarks/results/data_pipeline.json")
    args = parser.parse_args()
    device = torch.device(args.device)
    model_steps = args.model_steps or (20 if device.type == "cuda" else 2)
    torch.set_num_threads(1)  # one loader worker is one core
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t1 = time_generation(tmp / "w1", args.frames, workers=1)
        t2 = time_generation(tmp / "w2", args.frames, workers=2)
        root, cache = tmp / "w1", tmp / "cache"
        cold = seconds_per_sample(dataset(root, cache, cached=False), desc="files, cold pseudo-depth")
        warm = seconds_per_sample(dataset(root, cache, cached=False), desc="files, warm")
        warm_aug = seconds_per_sample(dataset(root, cache, cached=False, augment=AUGMENT), desc="files, augmented")
        start = time.perf_counter()
        built = dataset(root, cache, cached=True)
        seconds_per_sample(built, desc="building the frame cache")
        build_s = time.perf_counter() - start
        entry_bytes = sum(p.stat().st_size for p in (cache / "frames").rglob("*") if p.is_file()) / len(built)
        cached_plain = seconds_per_sample(dataset(root, cache, cached=True), passes=3, desc="cache, no augmentation")
        aug_ds = dataset(root, cache, cached=True, augment=AUGMENT)
        cached_aug, cached_aug_cpu, cached_aug_rates = per_sample(aug_ds, passes=3, desc="cache, augmented")
        loader_rate, loader_cpu_rate, loader_rates = loader_samples_per_s(aug_ds, passes=3)
        item_cpu = item_thread_cpu_ms(aug_ds, passes=3)
        photo_ms = photometric_ms_per_batch(aug_ds, device)  # on a CPU: one thread (on this shared 2-core
        # machine more threads oversubscribe: 2 threads measured 11x slower than 1 under load)
        torch.set_num_threads(os.cpu_count() or 1)  # the model: all the device's cores (or the GPU)
        cv2.setNumThreads(os.cpu_count() or 1)
        model = model_samples_per_s(aug_ds, device, model_steps)
    per_worker = 1.0 / cached_aug
    result = {
        "benchmark": "data_pipeline",
        "frames": args.frames,
        "image_size": [960, 540],
        "crop_px": 224,
        "augment": {k: getattr(AUGMENT, k) for k in ("photometric", "box_shift", "box_scale", "roll_deg")},
        "cpu_count": os.cpu_count(),
        "load_average": os.getloadavg(),
        "platform": platform.platform(),
        "device": str(device) + (f" ({torch.cuda.get_device_name(device)})" if device.type == "cuda" else ""),
        "synth_frames_per_s_1_worker": args.frames / t1,
        "synth_frames_per_s_2_workers": args.frames / t2,
        "synth_speedup_2_vs_1_workers": t1 / t2,
        "synth_seconds_for_1000_frames_2_workers": 1000 * t2 / args.frames,
        "dataset_samples_per_s_cold_cache": 1.0 / cold,
        "dataset_samples_per_s_warm_cache": 1.0 / warm,
        "dataset_warm_vs_cold_speedup": cold / warm,
        "files_samples_per_s_augmented": 1.0 / warm_aug,
        "frame_cache_build_s": build_s,
        "frame_cache_bytes_per_frame": entry_bytes,
        "cached_samples_per_s_per_worker": 1.0 / cached_plain,
        "cached_samples_per_s_per_worker_augmented": per_worker,
        "cached_samples_per_cpu_s_per_worker_augmented": 1.0 / cached_aug_cpu,
        "cached_batch_rates_per_worker_augmented": cached_aug_rates,
        "cached_vs_files_speedup_augmented": warm_aug / cached_aug,
        "dataloader_1_worker_samples_per_s_augmented": loader_rate,
        "dataloader_1_worker_samples_per_worker_cpu_s_augmented": loader_cpu_rate,
        "dataloader_1_worker_batch_rates_augmented": loader_rates,
        # The item itself, by the CPU time of the thread that made it: in this process and in the worker.
        "item_thread_cpu_ms_augmented": item_cpu,
        "item_thread_cpu_worker_vs_in_process": item_cpu["in_dataloader_worker"] / item_cpu["in_process"],
        "photometric_batch_ms_per_batch_of_8": photo_ms,
        "photometric_threads": 1 if device.type == "cpu" else None,
        "photometric_batch_samples_per_s": BATCH / photo_ms * 1e3,
        "model_train_samples_per_s": model["samples_per_s"],
        "model": f"resnet50 224 px batch {BATCH} preset full, bf16 {model['bf16']}, {model['steps']} steps",
        "workers_to_feed_the_model": model["samples_per_s"] / min(per_worker, loader_rate),
        "goal_samples_per_s_per_worker": GOAL_SAMPLES_PER_S_PER_WORKER,
        "goal_met_wall_clock": min(per_worker, loader_rate) >= GOAL_SAMPLES_PER_S_PER_WORKER,
        # On a shared machine a worker gets a share of a core: its rate per CPU second is what one core gives.
        "goal_met_per_worker_cpu_s": min(1.0 / cached_aug_cpu, loader_cpu_rate) >= GOAL_SAMPLES_PER_S_PER_WORKER,
        "goal_met_fastest_tenth": bool(
            min(cached_aug_rates["fastest_tenth"], loader_rates["fastest_tenth"]) >= GOAL_SAMPLES_PER_S_PER_WORKER
        ),
    }
    write_result(result, args.out)


if __name__ == "__main__":
    main()
