"""Logging throughput and call latency of a real MLflow server on sqlite against one on PostgreSQL, under the stress
test's load: 8 processes × 1 run each × 200 steps of 20 metrics (``benchmarks/tracking_load.py``), all at once.

Both servers are started here (PostgreSQL with ``initdb`` into a temporary folder, as the tests start it: see
``tests/servers.py``) and measured one after the other in one run, so that their ratio holds on a noisy machine.
Writes ``benchmarks/results/tracking_stores.json``: per store, metric rows per second (from the common start to the
last process's end), the median and p99 seconds of a call, and the failed calls (the goal: none).

    python benchmarks/tracking_stores.py [--processes 8 --steps 200 --metrics 20]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np
from _results import ROOT, write_result
from tracking_load import run_at_once

sys.path.insert(0, str(ROOT / "tests"))
from servers import NO_POSTGRES, PostgresServer, mlflow_server, postgres_available  # noqa: E402


def measure(store: str, postgres: PostgresServer | None, processes: int, steps: int, metrics: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp, mlflow_server(Path(tmp), store, postgres) as server:
        load = run_at_once(server.uri, processes, steps, metrics)
    calls = np.concatenate([run["calls_s"] for run in load["runs"]])
    rows = processes * steps * metrics
    return {
        "metric_rows": rows,
        "wall_s": load["wall_s"],
        "metrics_per_s": rows / load["wall_s"],
        "calls": int(calls.size),
        "call_median_ms": float(np.median(calls) * 1000),
        "call_p99_ms": float(np.quantile(calls, 0.99) * 1000),
        "failed_calls": sum(len(run["failed"]) for run in load["runs"]),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=__doc__)
    parser.add_argument("--processes", type=int, default=8)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--metrics", type=int, default=20)
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "tracking_stores.json"))
    args = parser.parse_args()
    if not postgres_available():
        raise SystemExit(NO_POSTGRES)
    load = (args.processes, args.steps, args.metrics)
    with PostgresServer() as pg:
        stores = {"sqlite": measure("sqlite", None, *load), "postgresql": measure("postgresql", pg, *load)}
    result = {
        "benchmark": "tracking_stores",
        "load": {"processes": args.processes, "steps": args.steps, "metrics_per_step": args.metrics},
        "server": "mlflow server --workers 1 on 127.0.0.1, artifacts on local disk",
        "stores": stores,
        "postgresql_over_sqlite_throughput": stores["postgresql"]["metrics_per_s"] / stores["sqlite"]["metrics_per_s"],
    }
    write_result(result, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
