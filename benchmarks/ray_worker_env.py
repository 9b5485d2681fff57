"""Two ways to give a local Ray's workers an environment variable (the sweep's RAY_API_SERVER_ADDRESS): a
``runtime_env={"env_vars": …}`` in ``ray.init``, or the variable set in the driver's environment while Ray starts
(what `pico_dist.sweep.driver.init_ray` does: the raylet inherits it, and its workers the raylet's). Each repeat is
a fresh process that starts a 2-CPU local Ray, four actors of 0.5 CPU that read the variable, and stops Ray; the
wall time of that process and the CPU seconds the whole machine was busy meanwhile (Ray's daemons and workers
included), the median of ``--repeats``, the two ways taking turns. Run it with nothing else going on.

    python benchmarks/ray_worker_env.py [--repeats 4] [--out benchmarks/results/ray_worker_env.json]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from _results import write_result
from suite_time import busy_cpu_s

#: The process each repeat runs: argv[1] is the way ("runtime_env" or "environ").
SESSION = """
import os, sys
import ray
way, value = sys.argv[1], "http://127.0.0.1:1"
kw = {"runtime_env": {"env_vars": {"PICO_BENCH_VAR": value}}} if way == "runtime_env" else {}
if way == "environ":
    os.environ["PICO_BENCH_VAR"] = value
ray.init(address="local", num_cpus=2, include_dashboard=False, **kw)

@ray.remote(num_cpus=0.5)
class Reader:
    def value(self):
        return os.environ.get("PICO_BENCH_VAR")

readers = [Reader.remote() for _ in range(4)]
assert ray.get([r.value.remote() for r in readers]) == [value] * 4
ray.shutdown()
"""

WAYS = ("runtime_env", "environ")


def one_session(way: str) -> dict[str, float]:
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    busy, start = busy_cpu_s(), time.perf_counter()
    subprocess.run([sys.executable, "-c", SESSION, way], check=True, capture_output=True, env=env, timeout=300)
    time.sleep(2)  # Ray's daemons exit after the driver: their last CPU seconds counted
    return {"wall_s": time.perf_counter() - start - 2, "busy_cpu_s": busy_cpu_s() - busy}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=4, help="sessions per way (the median is kept)")
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "ray_worker_env.json"))
    args = parser.parse_args()
    samples: dict[str, list[dict[str, float]]] = {way: [] for way in WAYS}
    for _ in range(args.repeats):
        for way in WAYS:
            samples[way].append(one_session(way))
            print(way, {k: round(v, 1) for k, v in samples[way][-1].items()}, file=sys.stderr)
    rows = {
        way: {key: round(statistics.median(s[key] for s in samples[way]), 1) for key in ("wall_s", "busy_cpu_s")}
        for way in WAYS
    }
    write_result(
        {
            "what": "a local 2-CPU Ray with four 0.5-CPU actors reading an environment variable, given to the "
            "workers by a runtime_env or inherited from the driver's environment (the sweep's way); the machine's "
            "busy CPU seconds and the wall time of each session (median of the repeats)",
            "repeats": args.repeats,
            "ways": rows,
            "busy_cpu_ratio_runtime_env_over_environ": round(
                rows["runtime_env"]["busy_cpu_s"] / rows["environ"]["busy_cpu_s"], 2
            ),
            "wall_ratio_runtime_env_over_environ": round(rows["runtime_env"]["wall_s"] / rows["environ"]["wall_s"], 2),
            "samples": samples,
        },
        args.out,
    )


if __name__ == "__main__":
    main()
