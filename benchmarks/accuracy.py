"""Accuracy of `rt` against `full` on one synthetic set (surgripe prior), fixed seeds, on this CPU, as JSON.

Writes a synthetic LND set (``pico-dist synth``: the surgripe pose prior, seed 0), trains PICO on it twice with
``configs/accuracy.yaml`` — preset ``rt`` (rotation + translation terms, no decoder) and preset ``full`` (the
paper's seven terms) — and evaluates the best checkpoint of each on TEST and TEST_OCC. The JSON holds per split
and preset the translation error, the official and the symmetry-aware rotation error, ADD(10%) and the mean ADD,
with the mean-pose baseline row, and each run's training time. The docs' benchmarks page shows it
(``docs/gen_pages.py``).

    python benchmarks/accuracy.py [--train 600] [--test 100] [--test-occ 100] [--data DIR] [overrides ...]

Target (issue 7): ``full``'s TEST rotation error at most one third of the baseline's; at most 45 minutes here.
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

from pico_dist.synth.generator import generate_dataset

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "accuracy.yaml"
PRESETS = ("rt", "full")
METRICS = ("trans_error_mm", "rot_error_deg", "rot_error_sym_deg", "add_10", "add_mean_mm")


def train(data: Path, out: Path, preset: str, overrides: list[str], config: Path = CONFIG) -> tuple[dict, float]:
    """Train ``preset`` with ``config`` on ``data`` into ``out``; (summary.json, wall seconds)."""
    cmd = [
        sys.executable,
        str(ROOT / "train.py"),
        "--config",
        str(config),
        f"data.root={data}",
        f"loss.preset={preset}",
        f"train.output.dir={out}",
        "--overwrite",  # a rerun replaces this script's own earlier run
        f"data.cache_dir={out.parent / 'cache'}",
        "tracking.enabled=false",
        *overrides,
    ]
    start = time.perf_counter()
    subprocess.run(cmd, check=True, env={**os.environ, "TQDM_DISABLE": "1"})
    return json.loads((out / "summary.json").read_text()), time.perf_counter() - start


def rows_of(summary: dict, preset: str) -> dict[str, dict[str, dict[str, float]]]:
    """{split key: {"ours": metrics, "baseline": metrics}} restricted to `METRICS`."""
    return {
        key: {side: {m: float(v[side][m]) for m in METRICS} for side in ("ours", "baseline")}
        for key, v in summary["evaluation"].items()
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--train", type=int, default=600, help="TRAIN frames")
    parser.add_argument("--test", type=int, default=100, help="TEST frames")
    parser.add_argument("--test-occ", type=int, default=100, help="TEST_OCC frames")
    parser.add_argument("--data", default=None, help="use this synthetic root instead of writing one")
    parser.add_argument("--work", default=None, help="folder for the data and runs (default: a temporary one)")
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "accuracy.json"))
    parser.add_argument("overrides", nargs="*", help="config overrides for both runs (section.key=value)")
    args = parser.parse_args()

    start = time.perf_counter()
    work = Path(args.work or tempfile.mkdtemp(prefix="pico_accuracy_"))
    data = Path(args.data) if args.data else work / "data"
    synth_s = 0.0
    if args.data is None:
        counts = {"TRAIN": args.train, "TEST": args.test, "TEST_OCC": args.test_occ}
        t0 = time.perf_counter()
        generate_dataset(data, tools=("LND",), counts=counts, seed=0, workers=os.cpu_count() or 1)
        synth_s = time.perf_counter() - t0
    runs = {}
    for preset in PRESETS:
        summary, seconds = train(data, work / preset, preset, args.overrides)
        runs[preset] = {
            "train_and_eval_s": round(seconds, 1),
            "epochs_run": summary["epochs_run"],
            "best_epoch": summary["best_epoch"],
            "splits": rows_of(summary, preset),
        }
    result = {
        "what": "rt vs full on one synthetic LND set (surgripe prior), configs/accuracy.yaml, fixed seeds",
        "config": str(CONFIG.relative_to(ROOT)),
        "overrides": args.overrides,
        "frames": {"TRAIN": args.train, "TEST": args.test, "TEST_OCC": args.test_occ} if args.data is None else None,
        "synth_s": round(synth_s, 1),
        "total_s": round(time.perf_counter() - start, 1),
        "runs": runs,
    }
    write_result(result, args.out)


if __name__ == "__main__":
    main()
