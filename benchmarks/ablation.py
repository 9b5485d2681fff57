"""The paper's ablation (Table 2) on the synthetic benchmark, from nothing to the report, in one command.

``make ablation`` runs this: it writes a synthetic LND set (TEST_OCC with the default occluders), trains the crop
detector as ``make demo`` does, runs the 6-preset × 3-seed grid through ``sweeps/ablation.py`` with
``configs/ablation.yaml`` (two trials at once, one core each; every trial evaluates its best checkpoint with the
detector's boxes, the paper's protocol, and with ground-truth mask boxes as an upper bound), and writes the report
(Table 2 over seeds, bootstrap intervals of each preset's difference from ``rt``, a verdict per claim of the paper,
the wall time of each part) into ``<out>/sweeps/ablation-LND/``, then the goal figures
(``benchmarks/ablation_goals.py``) into ``<out>/ablation_goals.{json,md}``; with ``--commit-results`` both go into
``benchmarks/results/ablation/``.

    python benchmarks/ablation.py [--out runs/ablation] [--train 600 --test 100 --test-occ 100] [overrides ...]
    python benchmarks/ablation.py --resume        # continue an interrupted run: finished parts and trials are kept

Every part is skipped on ``--resume`` when it finished before (the data set has its ``.complete`` marker, the
detector its ``detector.pt``); the grid continues from Tune's state and each unfinished trial from its last epoch.
The MLflow store is ``<out>/mlflow.db`` (served for the grid's trials by the sweep).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
CONFIG = ROOT / "configs" / "ablation.yaml"
RESULTS = ROOT / "benchmarks" / "results" / "ablation"
SWEEP_NAME = "ablation-LND"


def timed(parts: dict[str, float], name: str, cmd: list[str], env: dict[str, str] | None = None) -> None:
    """Run ``cmd`` and add its wall seconds to ``parts[name]`` (an interrupted run's part time adds up)."""
    print(f"[ablation] {name}: {' '.join(cmd)}", flush=True)
    start = time.perf_counter()
    try:
        subprocess.run(cmd, check=True, env={**os.environ, **(env or {})})
    finally:
        parts[name] = parts.get(name, 0.0) + time.perf_counter() - start


def synth_signature(args: argparse.Namespace) -> dict[str, int]:
    return {"train": args.train, "test": args.test, "test_occ": args.test_occ, "seed": args.data_seed}


def make_data(out: Path, args: argparse.Namespace, parts: dict[str, float]) -> Path:
    """``<out>/data``: a synthetic LND set, rewritten unless a finished one with the same counts is there."""
    data, marker = out / "data", out / "data" / ".complete"
    want = synth_signature(args)
    if marker.is_file() and json.loads(marker.read_text()) == want:
        print(f"[ablation] data: {data} is complete ({want}), kept")
        return data
    if data.exists():
        if not (data / "synth.json").is_file():
            raise SystemExit(f"{data}: exists and is not a synthetic set this command wrote; choose another --out")
        shutil.rmtree(data)  # an unfinished or differently sized set this command wrote
    cmd = [str(BIN / "pico-dist"), "synth", "--out", str(data), "--tools", "LND", "--train", str(args.train)]
    cmd += ["--test", str(args.test), "--test-occ", str(args.test_occ), "--seed", str(args.data_seed), "--workers", "2"]
    timed(parts, "synth_s", cmd)
    marker.write_text(json.dumps(want))
    return data


def make_detector(out: Path, data: Path, parts: dict[str, float], resume: bool) -> Path:
    """``<out>/detector/detector.pt``: the crop detector trained as ``make demo`` trains it (16 epochs)."""
    path = out / "detector" / "detector.pt"
    if resume and path.is_file():
        print(f"[ablation] detector: {path} exists, kept")
        return path
    cmd = [str(BIN / "pico-dist"), "train-detector", "--data", str(data), "--out", str(path.parent)]
    timed(parts, "detector_s", cmd + ["--epochs", "16", "--threads", "2"])
    return path


def fill_caches(out: Path, data: Path, args: argparse.Namespace, parts: dict[str, float]) -> None:
    """Compute every TRAIN frame's pseudo-depth and decoded region once, on both cores, into the cache the trials
    share (``data.cache_dir``): otherwise the grid's first trials each compute them, side by side, twice."""
    import torch
    from torch.utils.data import ConcatDataset, DataLoader

    from pico_dist.train.config import load_config
    from pico_dist.train.loop import build_datasets

    start = time.perf_counter()
    cfg = load_config(args.config, [f"data.root={data}", f"data.cache_dir={out / 'cache'}", *args.overrides])
    _, train_ds, val_ds = build_datasets(cfg)
    torch.set_num_threads(1)
    loader = DataLoader(ConcatDataset([train_ds, val_ds]), batch_size=None, num_workers=2)
    n = sum(1 for _ in loader)
    parts["cache_s"] = parts.get("cache_s", 0.0) + time.perf_counter() - start
    print(f"[ablation] caches: {n} TRAIN frames in {time.perf_counter() - start:.0f} s")


def run_grid(out: Path, data: Path, detector: Path, args: argparse.Namespace, parts: dict[str, float]) -> Path:
    """The grid through ``sweeps/ablation.py``; the earlier parts' times go into its report."""
    timings = out / "timings.json"
    timings.write_text(json.dumps(parts))
    cmd = [str(BIN / "python"), str(ROOT / "sweeps" / "ablation.py"), "--config", str(args.config)]
    cmd += ["--data", str(data), "--tools", "LND", "--seeds", str(args.seeds), "--name", SWEEP_NAME]
    cmd += ["--out", str(out / "sweeps"), "--num-cpus", "2", "--cpus-per-trial", "1", "--timings", str(timings)]
    cmd += ["--resume"] if args.resume and (out / "sweeps" / SWEEP_NAME / "tune").is_dir() else []
    overrides = [f"eval.detector={detector}", "eval.box_source=detector", f"data.cache_dir={out / 'cache'}"]
    env = {"MLFLOW_TRACKING_URI": f"sqlite:///{out / 'mlflow.db'}", "TQDM_DISABLE": "1"}
    timed(parts, "grid_s", cmd + overrides + list(args.overrides), env)
    return out / "sweeps" / SWEEP_NAME


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=__doc__)
    parser.add_argument("overrides", nargs="*", help="dotted overrides of configs/ablation.yaml for every trial")
    parser.add_argument("--out", default=str(ROOT / "runs" / "ablation"), help="where data, runs and MLflow go")
    parser.add_argument("--config", default=str(CONFIG))
    parser.add_argument("--train", type=int, default=600, help="TRAIN frames (10%% of them validate)")
    parser.add_argument("--test", type=int, default=100)
    parser.add_argument("--test-occ", type=int, default=100)
    parser.add_argument("--data-seed", type=int, default=0)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--resume", action="store_true", help="keep what an interrupted run finished")
    parser.add_argument("--commit-results", action="store_true", help="copy the report to benchmarks/results/")
    args = parser.parse_args()
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    parts_file = out / "parts.json"
    parts: dict[str, float] = json.loads(parts_file.read_text()) if args.resume and parts_file.is_file() else {}
    try:
        data = make_data(out, args, parts)
        detector = make_detector(out, data, parts, args.resume)
        fill_caches(out, data, args, parts)
        sweep_dir = run_grid(out, data, detector, args, parts)
    except subprocess.CalledProcessError as e:
        step = Path(e.cmd[1]).name
        print(f"[ablation] {step} exited {e.returncode}; continue with --resume (make ablation RESUME=1)")
        return 1
    finally:
        parts_file.write_text(json.dumps(parts, indent=1))
    if args.commit_results:
        RESULTS.mkdir(parents=True, exist_ok=True)
        for f in sorted(sweep_dir.glob("ablation*")):
            shutil.copy2(f, RESULTS / f.name)
        shutil.copy2(detector.with_suffix(".json"), RESULTS / "detector.json")
        print(f"[ablation] report copied to {RESULTS}")
    print(f"[ablation] parts (s): {json.dumps({k: round(v, 1) for k, v in parts.items()})}")
    goals = [str(BIN / "python"), str(ROOT / "benchmarks" / "ablation_goals.py"), "--out", str(out)]
    subprocess.run(goals + (["--commit-results"] if args.commit_results else []), check=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
