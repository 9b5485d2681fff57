"""What one ablation trial costs on this machine, per preset and crop size, and the grid budget that follows, as JSON.

Each probe is a real ``train.py`` run (the function a sweep trial runs) on a generated LND set, with the threads one
trial gets when ``--concurrent`` trials share the machine's cores (``OMP_NUM_THREADS``), and all probes of one
setting run side by side so that they compete for the cores as the grid's trials do. Read from each run's
summary.json and wall clock: training samples/s and the fixed cost (start-up, validation, final evaluation). The
JSON then gives, for every candidate (crop size, train frames, epochs), the predicted wall time of the 6-preset ×
3-seed grid, and the largest candidate that fits ``--limit-min``.

    python benchmarks/ablation_budget.py [--image-sizes 96 128] [--concurrent 2] [--limit-min 100]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _results import write_result

from pico_dist.data.dataset import train_val_split
from pico_dist.synth.generator import generate_dataset

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "ablation.yaml"
PROBE_PRESETS = ("rt", "full")  # the cheapest (no decoder) and the dearest (decoder + projection) row of the grid
#: A validation frame's cost in training samples (a forward pass without the backward one).
VALIDATION_COST = 1 / 3
#: How the grid's six presets cost relative to the probes: rt alone has no decoder; the other five run it.
GRID_PRESETS = {
    "rt": "rt",
    "rt+seg": "full",
    "rt+depth": "full",
    "rt+seg+depth": "full",
    "full": "full",
    "full-soft": "full",
}


def probe(
    data: Path, out: Path, preset: str, image_size: int, frames: int, epochs: int, threads: int
) -> subprocess.Popen:
    cmd = [
        sys.executable,
        str(ROOT / "train.py"),
        "--config",
        str(CONFIG),
        f"data.root={data}",
        f"loss.preset={preset}",
        f"data.image_size={image_size}",
        f"data.max_frames={frames}",
        f"train.epochs={epochs}",
        f"train.output.dir={out}",
        "--overwrite",  # a rerun replaces this script's own earlier run
        f"data.cache_dir={out.parent / 'cache'}",
        "eval.splits=[TEST]",
        "eval.box_source=mask",
        "tracking.enabled=false",
    ]
    env = {**os.environ, "TQDM_DISABLE": "1", "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    log = open(out.with_suffix(".log"), "w")  # noqa: SIM115 - closed with the process below
    return subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)


def measure(data: Path, tmp: Path, image_size: int, frames: int, epochs: int, threads: int, concurrent: int) -> dict:
    """Run the probe presets side by side (``concurrent`` at once); per preset: training samples/s in the last
    epoch and the fixed seconds of a run (start-up, caches, final evaluation: the wall time the samples do not
    explain)."""
    results = {}
    presets = list(PROBE_PRESETS)
    while presets:
        batch, presets = presets[:concurrent], presets[concurrent:]
        started = {}
        for p in batch:
            out = tmp / f"{p}-{image_size}"
            started[p] = (probe(data, out, p, image_size, frames, epochs, threads), time.perf_counter(), out)
        for p, (proc, t0, out) in started.items():
            if proc.wait() != 0:
                raise RuntimeError(f"probe {p} at {image_size} px failed; see {out.with_suffix('.log')}")
            wall = time.perf_counter() - t0
            hist = json.loads((out / "history.json").read_text())
            n_train, n_val = (len(i) for i in train_val_split(frames))
            rate = hist[-1]["perf/samples_per_s"]  # steady state (the first epoch also fills the caches)
            seen = (n_train + n_val * VALIDATION_COST) * len(hist)
            results[p] = {"samples_per_s": rate, "wall_s": wall, "fixed_s": max(0.0, wall - seen / rate)}
    return results


def grid_minutes(
    rates: dict, train_frames: int, epochs: int, val_fraction: float, seeds: int, concurrent: int
) -> float:
    """Predicted wall minutes of the grid: each trial's training samples / its rate + its fixed cost, the trials
    spread over ``concurrent`` slots."""
    samples = train_frames * ((1 - val_fraction) + val_fraction * VALIDATION_COST) * epochs
    trial_s = [
        samples / rates[GRID_PRESETS[p]]["samples_per_s"] + rates[GRID_PRESETS[p]]["fixed_s"] for p in GRID_PRESETS
    ]
    return sum(trial_s) * seeds / concurrent / 60.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--image-sizes", type=int, nargs="+", default=[96, 128])
    parser.add_argument("--probe-frames", type=int, default=96, help="TRAIN frames of each probe run")
    parser.add_argument("--probe-epochs", type=int, default=2)
    parser.add_argument("--concurrent", type=int, default=2, help="trials running at once in the grid")
    parser.add_argument("--limit-min", type=float, default=100.0, help="the grid's wall-time limit")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--out", default="benchmarks/results/ablation_budget.json")
    args = parser.parse_args()
    threads = max(1, (os.cpu_count() or 2) // args.concurrent)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        counts = {"TRAIN": args.probe_frames, "TEST": 16}
        data = generate_dataset(tmp / "data", tools=("LND",), counts=counts, workers=2, progress=False)
        rates = {
            str(s): measure(data, tmp, s, args.probe_frames, args.probe_epochs, threads, args.concurrent)
            for s in args.image_sizes
        }
    val_fraction = 0.1
    candidates = []
    for size in args.image_sizes:
        for frames in (240, 300, 400, 500, 600):
            for epochs in (8, 10, 12, 16, 20):
                minutes = grid_minutes(rates[str(size)], frames, epochs, val_fraction, args.seeds, args.concurrent)
                candidates.append({"image_size": size, "train_frames": frames, "epochs": epochs, "grid_min": minutes})
    fitting = [c for c in candidates if c["grid_min"] <= args.limit_min]
    result = {
        "benchmark": "ablation_budget",
        "load_avg_1min_at_end": os.getloadavg()[0],
        "config": str(CONFIG.relative_to(ROOT)),
        "threads_per_trial": threads,
        "concurrent_trials": args.concurrent,
        "probe": {"frames": args.probe_frames, "epochs": args.probe_epochs},
        "rates": rates,
        "limit_min": args.limit_min,
        "candidates": candidates,
        "largest_fitting": max(
            fitting, key=lambda c: c["train_frames"] * c["epochs"] * c["image_size"] ** 2, default=None
        ),
    }
    write_result(result, args.out)


if __name__ == "__main__":
    main()
