"""What a sweep costs beyond its trials: the smoke ablation grid on a local Ray, as JSON.

Runs the six presets × LND × 1 seed on ``configs/smoke.yaml`` (as ``sweeps/ablation.py --smoke``) through a local
MLflow server, and compares the sweep's wall time with its trials' own training time (each trial measures the
`train` call it makes: data, model, epochs, checkpoints, evaluation). With ``slots`` trials running at once,

    overhead = (wall × slots − Σ trial time) / Σ trial time

is the share of the trials' time spent on Ray start-up, scheduling, actor start, Tune's checkpoint copies,
reporting and the report. Goal (issue 8): under 15 % here.

Before the sweep, the same run times the two fixed costs no sweep on a fresh local Ray can avoid, each alone: a bare
``ray.init`` (local Ray, dashboard on, as the sweep starts it) and a fresh ``mlflow server`` on a new sqlite store
(migrations included). They start concurrently in a sweep, so the floor of the overhead is
``max(ray, mlflow) × slots / Σ trial time``: when it alone exceeds the goal, the goal cannot be met on that grid.

    python benchmarks/sweep_overhead.py [--data DIR] [--epochs 2] [--cpus 2] [overrides ...]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from _results import write_result

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=None, help="a synthetic root (default: write a small one)")
    parser.add_argument("--cpus", type=int, default=2, help="CPUs of the local Ray = trials at once")
    parser.add_argument("--epochs", type=int, default=None, help="train.epochs (default: the smoke config's)")
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "sweep_overhead.json"))
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()

    from pico_dist.sweep.cli import prepare_smoke_data
    from pico_dist.sweep.driver import SweepOptions, run_sweep
    from pico_dist.sweep.report import records_from_trials, write_report
    from pico_dist.sweep.space import ABLATION_PRESETS, ablation_space

    work = Path(tempfile.mkdtemp(prefix="pico_sweep_overhead_"))
    overrides = [*args.overrides, *([f"train.epochs={args.epochs}"] if args.epochs else [])]
    opts = SweepOptions(
        name="overhead",
        config=str(ROOT / "configs" / "smoke.yaml"),
        overrides=overrides,
        data_root=args.data,  # None: prepare_smoke_data writes the smoke set under the sweep's folder
        out_root=str(work / "sweeps"),
        num_cpus=args.cpus,
        gpus_per_trial=0.0,
        cpus_per_trial=1.0,
        tracking_uri=f"sqlite:///{work / 'mlflow.db'}",
    )
    prepare_smoke_data(opts)

    def report(result) -> None:
        write_report(records_from_trials([asdict(r) for r in result.rows]), result.sweep_dir)

    fixed = fixed_costs(work)
    t0, t0_epoch = time.perf_counter(), time.time()
    result = run_sweep(opts, ablation_space(list(ABLATION_PRESETS), ["LND"], [0]), on_done=report)
    wall = time.perf_counter() - t0
    trial_s = [float(r.metrics["train_s"]) for r in result.rows]
    slots = min(args.cpus, len(trial_s))
    total = sum(trial_s)
    phases = sweep_phases(trial_times(result.sweep_dir), t0_epoch, t0_epoch + wall, slots, total)
    write_result(
        {
            "what": "smoke ablation grid (6 presets x LND x 1 seed) on a local Ray: sweep wall time vs its trials",
            "slots": slots,
            "trials": len(trial_s),
            "wall_s": round(wall, 1),
            "trial_s": [round(t, 1) for t in trial_s],
            "sum_trial_s": round(total, 1),
            "overhead_fraction": round((wall * slots - total) / total, 3),
            "goal": "< 0.15",
            **phases,
            **fixed,
            "overhead_floor_fraction": round(max(fixed.values()) * slots / total, 3),
            "per_trial_status": [r.status for r in result.rows],
            "overrides": overrides,
        },
        args.out,
    )


def fixed_costs(work: Path) -> dict[str, float]:
    """Seconds to a ready local Ray (as `init_ray` starts it for the smoke grid's one-process trials: no dashboard)
    and to a ready fresh MLflow server, each measured alone and stopped again."""
    import ray

    from pico_dist.sweep.driver import init_ray
    from pico_dist.tracking.server import MlflowServer

    t = time.perf_counter()  # the server first: Ray's processes take a while to exit after shutdown
    MlflowServer(work / "fixed", backend_store_uri=f"sqlite:///{work / 'fixed' / 'mlflow.db'}").start().stop()
    mlflow_s = time.perf_counter() - t
    t = time.perf_counter()
    init_ray(None, 2, dashboard=False)
    ray_s = time.perf_counter() - t
    ray.shutdown()
    time.sleep(5.0)  # let the stopped Ray's processes exit before the sweep starts its own
    return {"ray_start_s": round(ray_s, 1), "mlflow_start_s": round(mlflow_s, 1)}


def trial_times(sweep_dir: Path) -> list[dict[str, Any]]:
    """Each finished trial's times, by start: ``started`` (``trial.json``), ``pid`` (its actor), ``ended``
    (``summary.json``'s mtime), ``done`` and ``train_s`` (``trial_done.json``), epoch seconds."""
    trials = []
    for d in (sweep_dir / "trials").iterdir():
        files = [d / name for name in ("trial.json", "summary.json", "trial_done.json")]
        if all(f.is_file() for f in files):
            info, done = json.loads(files[0].read_text()), json.loads(files[2].read_text())
            trials.append({"started": info["started"], "pid": info["pid"], "ended": files[1].stat().st_mtime,
                           "done": done["time"], "train_s": done["metrics"]["train_s"]})  # fmt: skip
    return sorted(trials, key=lambda t: t["started"])


def sweep_phases(trials: list[dict[str, Any]], start: float, end: float, slots: int, sum_trial_s: float) -> dict:
    """Where the overhead sits: start-up (sweep start to the first trial's start: MLflow server, Ray, Tune, the
    first actors), the span in which trials run (its own overhead: gaps between trials), and the tail (report,
    shutdown); `trial_times`' ``trials``."""
    first_start, last_end = trials[0]["started"], max(t["ended"] for t in trials)
    span = last_end - first_start
    return {
        "startup_s": round(first_start - start, 1),
        "trials_span_s": round(span, 1),
        "tail_s": round(end - last_end, 1),
        "overhead_fraction_within_span": round((span * slots - sum_trial_s) / sum_trial_s, 3),
        **actor_costs(trials),
    }


def actor_costs(trials: list[dict[str, Any]]) -> dict[str, Any]:
    """Where the time between trials goes. A trial's set-up is its start to its `train` call: done time − start −
    ``train_s``. The first trial on each actor (a new pid) pays the actor's imports of the training stack; a trial
    on a reused actor does not. The gap: from a trial's end to the start of the next one on the same actor."""
    first, reused, gaps, last_done = [], [], [], {}
    for t in trials:
        (reused if t["pid"] in last_done else first).append(t["done"] - t["started"] - t["train_s"])
        if t["pid"] in last_done:
            gaps.append(t["started"] - last_done[t["pid"]])
        last_done[t["pid"]] = t["done"]
    return {
        "actors": len(last_done),
        "first_trial_on_actor_setup_s": _mean(first),
        "reused_actor_setup_s": _mean(reused),
        "gap_between_trials_on_an_actor_s": _mean(gaps),
    }


def _mean(xs: list[float]) -> float | None:
    return round(sum(xs) / len(xs), 2) if xs else None


if __name__ == "__main__":
    main()
