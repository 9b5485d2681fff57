"""One process's share of a tracking load: one MLflow run that logs what a training run logs, each call timed.

The run logs params, tags, one dataset input (``LND/TRAIN`` with a fixed digest: the same for every process, so that
concurrent processes race to insert it), ``--steps`` steps of ``--metrics`` metrics (one ``log_batch`` per step, as
`pico_dist.tracking.client.Tracker.log_metrics` sends them) and an artifact, then ends. A failed call is counted, never
retried here: what reaches this caller is what would reach the training loop. The dataset input goes through the
run's outbox (`pico_dist.tracking.outbox.Outbox`), as a training run sends it: the outbox sends a duplicate-key answer
again, and the call fails when the outbox refused or kept the record. Prints one JSON line: the run id, the
seconds of every call, the failed calls and their errors. Used by ``tests/test_tracking_stress.py`` and
``benchmarks/tracking_stores.py`` (N of them at once).

    python benchmarks/tracking_load.py --uri http://127.0.0.1:5000 --index 0 [--steps 200 --metrics 20]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

#: The dataset input every process logs (the same split, the same digest).
DATASET = {"name": "LND/TRAIN", "digest": "0123456789abcdef", "context": "training"}
PARAMS = 12  # params per run (a training run logs its flattened config: dozens)
TAGS = 4


def log_run(uri: str, experiment: str, index: int, steps: int, metrics: int) -> dict[str, Any]:
    """One run's load against ``uri``: ``{"index", "run_id", "calls_s": [...], "failed": [errors], "wall_s"}``."""
    from mlflow import MlflowClient
    from mlflow.entities import Metric, Param, RunTag

    from pico_dist.tracking.ui import ensure_experiment

    client = MlflowClient(uri)
    calls_s: list[float] = []
    failed: list[str] = []

    def call(fn: Callable[[], Any]) -> Any:
        start = time.perf_counter()
        try:
            return fn()
        except Exception as e:  # noqa: BLE001 - counted: a failed call is what this load measures
            failed.append(f"{type(e).__name__}: {' '.join(str(e).split())[:300]}")
        finally:
            calls_s.append(time.perf_counter() - start)

    wall = time.perf_counter()
    exp_id = call(lambda: ensure_experiment(uri, experiment))
    run = call(lambda: client.create_run(exp_id, run_name=f"load-{index}"))
    run_id = run.info.run_id
    call(lambda: client.log_batch(run_id, params=[Param(f"p{j}", str(j * index)) for j in range(PARAMS)]))
    call(lambda: client.log_batch(run_id, tags=[RunTag(f"t{j}", f"v{index}") for j in range(TAGS)]))
    call(lambda: _log_dataset_input(uri, run_id))
    for step in range(steps):
        now = int(time.time() * 1000)
        batch = [Metric(f"m{j:02d}", float(step * metrics + j), now, step) for j in range(metrics)]
        call(lambda batch=batch: client.log_batch(run_id, metrics=batch))
    with tempfile.TemporaryDirectory() as tmp:
        artifact = Path(tmp) / f"artifact-{index}.txt"
        artifact.write_text(f"run {index}\n" * 100)
        call(lambda: client.log_artifact(run_id, str(artifact)))
    call(lambda: client.set_terminated(run_id))
    return {
        "index": index,
        "run_id": run_id,
        "calls_s": calls_s,
        "failed": failed,
        "wall_s": time.perf_counter() - wall,
    }


def _log_dataset_input(uri: str, run_id: str) -> None:
    """The `DATASET` input of ``run_id`` sent through a run's outbox; raises when the outbox did not deliver it."""
    from pico_dist.tracking.datasets import dataset_input
    from pico_dist.tracking.outbox import Outbox

    fields, tags = dataset_input(DATASET["name"], DATASET["digest"], "/data/LND/TRAIN", DATASET["context"])
    with tempfile.TemporaryDirectory() as spool:
        box = Outbox(uri, run_id, spool).start()
        box.log_dataset(fields, tags)
        spooled = box.close()
    if box.dropped or spooled is not None:
        raise RuntimeError(f"the outbox did not deliver the dataset input (refused: {box.dropped}, kept: {spooled})")


def run_at_once(uri: str, processes: int, steps: int, metrics: int, experiment: str = "tracking-load") -> dict:
    """``processes`` loads (this script, one process each) started together against ``uri``; returns their JSON lines
    (``runs``) and the wall seconds from the common start to the last one's end."""
    import subprocess

    start_at = time.time() + 3.0  # every interpreter has imported MLflow by then
    cmd = [sys.executable, __file__, "--uri", uri, "--experiment", experiment, "--steps", str(steps)]
    cmd += ["--metrics", str(metrics), "--start-at", str(start_at)]
    procs = [subprocess.Popen([*cmd, "--index", str(i)], stdout=subprocess.PIPE, text=True) for i in range(processes)]
    outs = [p.communicate(timeout=900)[0] for p in procs]
    wall = time.time() - start_at
    bad = [i for i, p in enumerate(procs) if p.returncode != 0]
    if bad:
        raise RuntimeError(f"load processes {bad} exited non-zero")
    return {"runs": [json.loads(o.strip().splitlines()[-1]) for o in outs], "wall_s": wall}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--uri", required=True)
    parser.add_argument("--experiment", default="tracking-load")
    parser.add_argument("--index", type=int, default=0)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--metrics", type=int, default=20)
    parser.add_argument("--start-at", type=float, default=0.0, help="time.time() to start at (all processes at once)")
    args = parser.parse_args()
    time.sleep(max(0.0, args.start_at - time.time()))
    print(json.dumps(log_run(args.uri, args.experiment, args.index, args.steps, args.metrics)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
