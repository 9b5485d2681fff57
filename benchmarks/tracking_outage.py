"""How long a training step waits on MLflow logging while the tracking server is down, as JSON.

A real `mlflow server` (sqlite store in a temporary folder) takes a `Tracker` run; then it is killed (SIGKILL, with
the processes it started) and the smoke config's training steps go on, each followed by the `Tracker.log_metrics`
call of an epoch's metrics (the keys a real smoke epoch logs). Timed: the training step (forward, losses, backward,
optimiser step of ``configs/smoke.yaml``: resnet18, 64 px, batch 4, preset full), each `Tracker.log_metrics` call with
the server down (after training steps, and back to back), the same call with the server up, and `Tracker.end` with
the server down (its bounded wait, ``$PICO_TRACKING_FLUSH_TIMEOUT_S``, then the outbox written to disk).

Goal (issue: runs that outlive the tracking server): the p99 of the call with the server down under 5 % of the
median training step. MLflow's own retry settings are left as the environment has them (by default 7 retries with
backoff: minutes per call, which the outbox's thread, not the step, sits through).

    python benchmarks/tracking_outage.py [--steps 30] [--calls 5000] [--out benchmarks/results/tracking_outage.json]
"""

from __future__ import annotations

import argparse
import os
import platform
import signal
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import psutil
import torch
from _results import write_result

ROOT = Path(__file__).resolve().parents[1]
GOAL_FRACTION = 0.05
FLUSH_TIMEOUT_S = 2.0


def stats(seconds: list[float]) -> dict:
    a = np.asarray(seconds)
    return {
        "calls": len(a),
        "median_s": float(np.median(a)),
        "p99_s": float(np.percentile(a, 99)),
        "max_s": float(a.max()),
        "mean_s": float(a.mean()),
    }


def kill_tree(pid: int) -> None:
    """SIGKILL the process ``pid`` and the processes it started (the server's workers), by their ids."""
    root = psutil.Process(pid)
    procs = [*root.children(recursive=True), root]
    for p in procs:
        p.send_signal(signal.SIGKILL)
    psutil.wait_procs(procs, timeout=30)


def smoke_training(data: Path, cache: Path):
    """The smoke config's model, optimiser, a training batch and the step function; plus one epoch's real metrics
    (`train_one_epoch` + `validate`), whose keys the timed log calls carry."""
    from pico_dist.data.photometric import photometric_generator, prepare_images
    from pico_dist.train.config import load_config
    from pico_dist.train.loop import (
        build_accelerator,
        build_datasets,
        build_model,
        train_one_epoch,
        training_step,
        validate,
    )

    cfg = load_config(ROOT / "configs" / "smoke.yaml", [f"data.root={data}", f"data.cache_dir={cache}"])
    accelerator = build_accelerator(cfg, cfg.loss)
    split, train_ds, val_ds = build_datasets(cfg)
    loader = torch.utils.data.DataLoader(train_ds, batch_size=cfg.train.batch_size, shuffle=False)
    val_loader = torch.utils.data.DataLoader(val_ds, batch_size=cfg.train.batch_size, shuffle=False)
    model = build_model(cfg, train_ds)
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.train.optimizer.lr)
    model, optimizer, loader, val_loader = accelerator.prepare(model, optimizer, loader, val_loader)
    logs = train_one_epoch(model, loader, optimizer, cfg.loss, accelerator, cfg, 0)
    logs.update(validate(model, val_loader, cfg.loss, accelerator, split, cfg.train.precision.channels_last))
    logs["lr"] = optimizer.param_groups[0]["lr"]
    photo = photometric_generator(cfg.train.seed, 0, 0, accelerator.device)
    batch = next(iter(loader))
    batch = {**batch, "image": prepare_images(batch["image"], cfg.data.augment, photo)}

    def step() -> None:
        training_step(model, batch, optimizer, cfg.loss, accelerator, cfg.train.optimizer.clip_grad_norm)

    return step, logs, cfg


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=30, help="timed training steps with the server down")
    parser.add_argument("--calls", type=int, default=5000, help="back-to-back log calls with the server down")
    parser.add_argument("--data", default=None, help="a synthetic root (default: write a small one)")
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "tracking_outage.json"))
    args = parser.parse_args()

    from pico_dist.synth.generator import generate_dataset
    from pico_dist.tracking.client import Tracker
    from pico_dist.tracking.server import MlflowServer

    work = Path(tempfile.mkdtemp(prefix="pico_tracking_outage_"))
    data = Path(args.data) if args.data else generate_dataset(
        work / "data", tools=("LND",), counts={"TRAIN": 16, "TEST": 4, "TEST_OCC": 4}, progress=False
    )  # fmt: skip
    step, logs, cfg = smoke_training(data, work / "cache")
    print(f"one epoch's metrics: {len(logs)} keys")

    os.environ["PICO_TRACKING_FLUSH_TIMEOUT_S"] = str(FLUSH_TIMEOUT_S)
    server = MlflowServer(work / "mlflow").start()
    tracker = Tracker(True, server.uri, "pico-bench-tracking-outage", "outage", outbox_dir=work / "outbox")
    from pico_dist.train.config import flatten

    tracker.log_params(flatten(cfg.to_dict()))
    up = []
    for i in range(200):
        t0 = time.perf_counter()
        tracker.log_metrics(logs, step=i)
        up.append(time.perf_counter() - t0)
        time.sleep(0.005)  # the sender keeps up, as between real steps
    deadline = time.monotonic() + 120
    while tracker._outbox.pending and time.monotonic() < deadline:
        time.sleep(0.1)

    kill_tree(server._proc.pid)
    server._proc.wait(timeout=30)
    killed = time.monotonic()
    step()  # warm-up after the kill
    step_s, down_in_training = [], []
    for i in range(args.steps):
        t0 = time.perf_counter()
        step()
        t1 = time.perf_counter()
        tracker.log_metrics(logs, step=1000 + i)
        down_in_training.append(time.perf_counter() - t1)
        step_s.append(t1 - t0)
    down_back_to_back = []
    for i in range(args.calls):
        t0 = time.perf_counter()
        tracker.log_metrics(logs, step=2000 + i)
        down_back_to_back.append(time.perf_counter() - t0)
    pending = tracker._outbox.pending
    outage_s = time.monotonic() - killed
    t0 = time.perf_counter()
    tracker.end()
    end_s = time.perf_counter() - t0
    spooled = sorted((work / "outbox").glob("*.jsonl"))
    spooled_lines = sum(len(p.read_text().splitlines()) for p in spooled)
    server.stop()

    step_median = statistics.median(step_s)
    down = stats(down_in_training + down_back_to_back)
    retry_env = {k: v for k, v in os.environ.items() if k.startswith("MLFLOW_HTTP_REQUEST")}
    write_result(
        {
            "benchmark": "tracking_outage",
            "what": "Tracker.log_metrics (one epoch's metrics) with the MLflow server killed, against a smoke "
            "training step",
            "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, {platform.platform()}",
            "torch_threads": torch.get_num_threads(),
            "config": "configs/smoke.yaml (resnet18, 64 px, batch 4, preset full)",
            "mlflow_retry_env": retry_env or "MLflow's defaults (7 retries, backoff factor 2, 120 s timeout)",
            "metrics_per_call": len(logs),
            "train_step_s": {"median_s": step_median, "p99_s": float(np.percentile(step_s, 99)), "steps": args.steps},
            "log_metrics_server_up": stats(up),
            "log_metrics_server_down": down,
            "log_metrics_server_down_after_a_step": stats(down_in_training),
            "log_metrics_server_down_back_to_back": stats(down_back_to_back),
            "queued_while_down": pending,
            "outage_s": outage_s,
            "end_with_server_down_s": end_s,
            "flush_timeout_s": FLUSH_TIMEOUT_S,
            "outbox_records_written": spooled_lines,
            "goal": f"p99 of the call with the server down < {GOAL_FRACTION:.0%} of the median training step",
            "p99_fraction_of_step": down["p99_s"] / step_median,
            "median_fraction_of_step": down["median_s"] / step_median,
            "goal_met": down["p99_s"] < GOAL_FRACTION * step_median,
        },
        args.out,
    )


if __name__ == "__main__":
    main()
