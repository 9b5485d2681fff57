"""Benchmark of the data pipeline, written as JSON.

- synthetic generation: frames/s with 1 and with 2 worker processes (and the implied time for 1,000 frames);
- Dataset: samples/s with a cold pseudo-depth cache (computed and written) and with it warm (read back).
Ratios (warm/cold, 2 workers/1 worker) are measured in the same run; absolute numbers depend on the machine.

    python benchmarks/data_pipeline.py [--frames 200] [--out benchmarks/results/data_pipeline.json]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

from _results import write_result

from pico_dist.data.dataset import PICODataset
from pico_dist.data.surgripe import SurgRIPESplit
from pico_dist.synth.generator import generate_dataset


def time_generation(out: Path, frames: int, workers: int) -> float:
    start = time.perf_counter()
    generate_dataset(
        out, tools=("LND",), counts={"TRAIN": frames, "TEST": 0, "TEST_OCC": 0}, workers=workers, progress=False
    )
    return time.perf_counter() - start


def time_dataset(root: Path, cache: Path) -> float:
    ds = PICODataset(SurgRIPESplit(root, "LND", "TRAIN"), cache_dir=cache)
    start = time.perf_counter()
    for i in range(len(ds)):
        ds[i]
    return (time.perf_counter() - start) / len(ds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--out", default="benchmarks/results/data_pipeline.json")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t1 = time_generation(tmp / "w1", args.frames, workers=1)
        t2 = time_generation(tmp / "w2", args.frames, workers=2)
        cold = time_dataset(tmp / "w1", tmp / "cache")
        warm = time_dataset(tmp / "w1", tmp / "cache")
    result = {
        "benchmark": "data_pipeline",
        "frames": args.frames,
        "image_size": [960, 540],
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "synth_frames_per_s_1_worker": args.frames / t1,
        "synth_frames_per_s_2_workers": args.frames / t2,
        "synth_speedup_2_vs_1_workers": t1 / t2,
        "synth_seconds_for_1000_frames_2_workers": 1000 * t2 / args.frames,
        "dataset_samples_per_s_cold_cache": 1.0 / cold,
        "dataset_samples_per_s_warm_cache": 1.0 / warm,
        "dataset_warm_vs_cold_speedup": cold / warm,
    }
    write_result(result, args.out)


if __name__ == "__main__":
    main()
