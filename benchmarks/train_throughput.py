"""Training throughput on the CPU with 1 and 2 processes (gloo DDP), written as JSON.

Runs ``train.py`` under ``accelerate launch`` on a generated synthetic data set and reads each run's
summary.json: global samples/s (mean over epochs) and the share of step time spent waiting for data.
Both runs happen in this one invocation so that their ratio is comparable; on a 2-core machine two ranks
compete for the same cores, so expect a ratio near or below 1 here and near-linear scaling on GPUs.

    python benchmarks/train_throughput.py [--frames 48] [--epochs 2] [--image-size 64] [--workers 1]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

from _results import write_result

from pico_dist.synth.generator import generate_dataset

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now (no fixed port: runs may overlap)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_training(data: Path, out: Path, processes: int, args: argparse.Namespace) -> dict:
    launcher = [
        str(Path(sys.executable).parent / "accelerate"),
        "launch",
        "--num_processes",
        str(processes),
        "--num_machines",
        "1",
        "--mixed_precision",
        "no",
        "--dynamo_backend",
        "no",
        "--main_process_port",
        str(free_port()),
    ]
    if processes > 1:
        launcher.insert(2, "--multi_gpu")
    cmd = [
        *launcher,
        str(ROOT / "train.py"),
        "--config",
        str(ROOT / "configs/smoke.yaml"),
        f"data.root={data}",
        f"train.output.dir={out}",
        "--overwrite",  # a rerun replaces this script's own earlier run
        f"data.cache_dir={out.parent / 'cache'}",
        f"data.max_frames={args.frames}",
        f"train.epochs={args.epochs}",
        f"data.image_size={args.image_size}",
        f"data.num_workers={args.workers}",
        "train.batch_size=4",
        "eval.at_end=false",
        "tracking.enabled=false",
    ]
    env = {**os.environ, "OMP_NUM_THREADS": str(max(1, (os.cpu_count() or 2) // processes))}
    subprocess.run(cmd, check=True, env=env, cwd=out.parent, stdout=subprocess.DEVNULL)
    s = json.loads((out / "summary.json").read_text())
    return {
        "world_size": s["world_size"],
        "samples_per_s": s["samples_per_s"],
        "data_wait_fraction": s["data_wait_fraction"],
        "epochs": s["epochs_run"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=48)
    parser.add_argument("--epochs", type=int, default=2)
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--out", default="benchmarks/results/train_throughput.json")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        data = generate_dataset(tmp / "data", tools=("LND",), counts={"TRAIN": args.frames}, progress=False)
        runs = {f"{n}_process": run_training(data, tmp / f"run{n}", n, args) for n in (1, 2)}
    result = {
        "benchmark": "train_throughput",
        "device": "cpu",
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "config": {
            "encoder": "resnet18",
            "image_size": args.image_size,
            "batch_size_per_process": 4,
            "frames": args.frames,
            "epochs": args.epochs,
            "dataloader_workers": args.workers,
        },
        "runs": runs,
        "speedup_2_vs_1_process": runs["2_process"]["samples_per_s"] / runs["1_process"]["samples_per_s"],
    }
    write_result(result, args.out)


if __name__ == "__main__":
    main()
