"""TEST and TEST_OCC errors of the demo's training with and without synthetic occluders, as JSON.

Trains ``configs/demo.yaml`` (preset ``full``, 10 epochs) on the demo set (``data/demo`` when `make demo` wrote it,
else the same set written here: LND, 240 TRAIN, 40 TEST, 40 TEST_OCC, seed 0) once per variant — no occluders,
``data.augment.occlusion_probability=0.5`` with shares 0.2-0.6 (TEST_OCC's), and 0.3 with shares 0.1-0.4 — and
evaluates each best checkpoint on TEST and TEST_OCC (translation, official and symmetry-aware rotation, ADD(10%)).
One run per variant, fixed seeds: about 3 minutes each on 2 CPU cores.

    python benchmarks/occlusion_augment.py [--data DIR] [--out benchmarks/results/occlusion_augment.json]
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

from _results import write_result
from accuracy import ROOT, rows_of, train

from pico_dist.synth.generator import generate_dataset

CONFIG = ROOT / "configs" / "demo.yaml"
DEMO_COUNTS = {"TRAIN": 240, "TEST": 40, "TEST_OCC": 40}  # the Makefile's `pico-dist synth` line
VARIANTS = {
    "none": [],
    "p0.5_shares0.2-0.6": [
        "data.augment.occlusion_probability=0.5",
        "data.augment.occlusion_min=0.2",
        "data.augment.occlusion_max=0.6",
    ],
    "p0.3_shares0.1-0.4": [
        "data.augment.occlusion_probability=0.3",
        "data.augment.occlusion_min=0.1",
        "data.augment.occlusion_max=0.4",
    ],
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", default=None, help="a synthetic root (default: data/demo, or one written here)")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "occlusion_augment.json"))
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(args.data) if args.data else ROOT / "data" / "demo"
        if not (data / "LND" / "TEST_OCC").is_dir():
            data = generate_dataset(Path(tmp) / "data", tools=("LND",), counts=DEMO_COUNTS, seed=0, workers=2)
        runs = {}
        for name, overrides in VARIANTS.items():
            summary, seconds = train(data, Path(tmp) / name, "full", overrides, config=CONFIG)
            runs[name] = {"overrides": overrides, "train_and_eval_s": round(seconds, 1), **rows_of(summary, "full")}
    config = str(CONFIG.relative_to(ROOT))
    write_result(
        {"config": config, "cpu_count": os.cpu_count(), "load_average": os.getloadavg(), "runs": runs}, args.out
    )


if __name__ == "__main__":
    main()
