"""Cost of one PICO training step on the CPU, per loss preset, written as JSON.

For each configuration (a small one: resnet18 at 128 px; the paper's: resnet50 at 224 px), batch 8:
- forward + backward + optimiser step time per preset (median of ``--steps`` after one warm-up step);
- the decoder-free forward time (the real-time path) against the full forward;
- the cost of the projection term (``hull``, the paper's, and ``soft``) as a fraction of the ``full`` step;
- parameter counts and FLOPs of both paths;
- the value of every loss term for the untrained network (to check that no term dominates).
Times are medians of one run on this machine; compare the ratios, not the absolute numbers.

    python benchmarks/step_cost.py [--steps 3] [--configs small paper] [--out benchmarks/results/step_cost.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import torch
from _results import write_result
from torch.utils.data import DataLoader

from pico_dist.data.config import DataConfig
from pico_dist.data.dataset import PICODataset
from pico_dist.data.surgripe import SurgRIPESplit
from pico_dist.losses import PRESETS, LossConfig
from pico_dist.losses.total import compute_losses, loss_term
from pico_dist.models import PICO, count_flops, count_parameters
from pico_dist.synth.generator import generate_dataset

CONFIGS = {"small": ("resnet18", 128), "paper": ("resnet50", 224)}


def median_time(fn, steps: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(steps):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def bench_config(root: Path, cache: Path, encoder: str, size: int, steps: int, batch_size: int) -> dict:
    split = SurgRIPESplit(root, "LND", "TRAIN")
    ds = PICODataset(split, config=DataConfig(image_size=size), cache_dir=cache)
    batch = next(iter(DataLoader(ds, batch_size=batch_size)))
    torch.manual_seed(0)
    model = PICO(encoder).train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)

    def step(cfg: LossConfig) -> None:
        out = model(batch["image"]) if cfg.needs_decoder else model.forward_pose(batch["image"])
        total, _ = compute_losses(out, batch, cfg)
        opt.zero_grad(set_to_none=True)
        total.backward()
        opt.step()

    result: dict = {"encoder": encoder, "image_size": size, "batch_size": batch_size, "step_s": {}}
    # Every term's value for the untrained network (the units are chosen so that none dominates).
    with torch.no_grad():
        every_term = LossConfig(preset="full", weights={"projection_soft": 1.0})
        _, init = compute_losses(model(batch["image"]), batch, every_term)
    result["initial_loss_terms"] = {k: v.item() for k, v in init.items()}
    for preset in PRESETS:
        cfg = LossConfig(preset=preset)
        result["step_s"][preset] = median_time(lambda cfg=cfg: step(cfg), steps)

    model.eval()
    with torch.no_grad():
        full_fwd = median_time(lambda: model(batch["image"]), steps)
        pose_fwd = median_time(lambda: model.forward_pose(batch["image"]), steps)
        out = model(batch["image"])
    model.train()
    full = LossConfig(preset="full")
    hull_s = median_time(lambda: loss_term(full, "projection")(out, batch), steps)
    soft_out = {k: v.detach().requires_grad_(True) for k, v in out.items()}
    soft_s = median_time(lambda: loss_term(full, "projection_soft")(soft_out, batch).mean().backward(), steps)
    result.update(
        forward_full_s=full_fwd,
        forward_pose_only_s=pose_fwd,
        pose_only_speedup=full_fwd / pose_fwd,
        projection_hull_s=hull_s,
        projection_soft_fwd_bwd_s=soft_s,
        projection_hull_fraction_of_full_step=hull_s / result["step_s"]["full"],
        projection_soft_fraction_of_full_soft_step=soft_s / result["step_s"]["full-soft"],
        parameters_full=count_parameters(model),
        parameters_pose_path=count_parameters(model.encoder) + count_parameters(model.pose),
        gflops_full=count_flops(model, size) / 1e9,
        gflops_pose_path=count_flops(model, size, pose_only=True) / 1e9,
    )
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3)
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    parser.add_argument("--out", default="benchmarks/results/step_cost.json")
    args = parser.parse_args()
    results = {
        "benchmark": "step_cost",
        "device": "cpu",
        "torch_threads": torch.get_num_threads(),
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "configs": {},
    }
    with tempfile.TemporaryDirectory() as tmp:
        root = generate_dataset(Path(tmp) / "data", tools=("LND",), counts={"TRAIN": args.batch_size}, progress=False)
        for name in args.configs:
            encoder, size = CONFIGS[name]
            results["configs"][name] = bench_config(
                root, Path(tmp) / "cache", encoder, size, args.steps, args.batch_size
            )
            print(name, json.dumps(results["configs"][name], indent=2), flush=True)
    write_result(results, args.out)


if __name__ == "__main__":
    main()
