"""Where the test suite's time goes: the whole pytest run (as `make test` runs it, on every core), its wall time,
the CPU seconds the machine spent meanwhile, those seconds by kind of process, and the slowest tests, as JSON.

A sampler reads ``/proc`` every ``--interval`` seconds during the run: each process's own CPU time (user + system,
not its children's) under the kind its command line names (the pytest workers, training and CLI subprocesses, Ray's
trial actors, Ray's other processes, MLflow servers, PostgreSQL, sweep drivers). A process that lives shorter than
one interval can be missed, so the kinds add up to a little less than ``busy_cpu_s`` (from ``/proc/stat``). The run
is as noisy as the machine: run it with nothing else going on. ``least_wall_s`` is ``busy_cpu_s`` over the cores:
the wall time that much CPU work takes even with every core busy all the time, which no scheduling of the tests
goes below.

    python benchmarks/suite_time.py [--slowest 10] [--out benchmarks/results/suite_time.json] [pytest args ...]
    python benchmarks/suite_time.py --out benchmarks/results/suite_time_fast.json -- -m "not slow"  # make test-fast
    python benchmarks/suite_time.py --per-test --out benchmarks/results/suite_time_slow.json -- -m slow

``--per-test`` runs the tests one at a time (``-n 0``) and adds each test's wall time and the machine's busy CPU
seconds while it ran (`_per_test_busy.py`), most first, and their sum over the cores: the least wall time of those
tests even on every core at once.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path

from _results import write_result

PLUGIN = "_per_test_busy"  # benchmarks/_per_test_busy.py, a pytest plugin
ROWS_ENV = "PICO_PER_TEST_BUSY"  # the file the plugin appends its rows to

ROOT = Path(__file__).resolve().parents[1]
TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")

#: (kind, a pattern of the command line), first match wins: the order puts the specific before the general.
KINDS = [
    ("MLflow servers", r"mlflow server|uvicorn .*mlflow"),
    ("PostgreSQL", r"^postgres|postgresql/\d+/bin"),
    ("Ray trial actors", r"^ray::(ImplicitFunc|RayTrainWorker)"),
    (
        "Ray: other actors and daemons",
        r"^ray::|raylet|gcs_server|dashboard|log_monitor|monitor\.py|runtime_env|default_worker\.py|bin/ray ",
    ),
    ("sweep drivers and reports", r"sweeps/\w+\.py|sweep_faults\.py"),
    ("training and CLI subprocesses", r"train\.py|accelerate|ddp_one_step|multinode_step|pico-dist|pico_dist"),
    ("pytest and its workers", r"pytest|exec\(eval\(sys"),
]


def kind_of(cmdline: str) -> str:
    for kind, pattern in KINDS:
        if re.search(pattern, cmdline):
            return kind
    return "other"


def proc_cpu_s(pid: str) -> tuple[float, str] | None:
    """(own user + system CPU seconds, start time in ticks: with the pid, a process's identity), None if gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat[stat.rfind(")") + 2 :].split()
    return (int(fields[11]) + int(fields[12])) * TICK_S, fields[19]


def cmdline_of(pid: str) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
    except OSError:
        return ""


def busy_cpu_s() -> float:
    """CPU seconds this machine spent busy since boot (all but idle and iowait), from /proc/stat."""
    values = [int(v) for v in Path("/proc/stat").read_text().splitlines()[0].split()[1:9]]
    return (sum(values) - values[3] - values[4]) * TICK_S


class Sampler(threading.Thread):
    """Samples every process's own CPU time and command line until `stop`; `by_kind` sums the CPU spent meanwhile."""

    def __init__(self, interval_s: float):
        super().__init__(daemon=True)
        self.interval_s = interval_s
        self._stop_event = threading.Event()
        self.start_cpu: dict[tuple[str, str], float] = {}  # what processes alive at the start had spent already
        self.last_cpu: dict[tuple[str, str], float] = {}
        self.cmdline: dict[tuple[str, str], str] = {}

    def sample(self, first: bool = False) -> None:
        for pid in (p for p in os.listdir("/proc") if p.isdigit()):
            got = proc_cpu_s(pid)
            if got is None:
                continue
            key = (pid, got[1])
            if first:
                self.start_cpu[key] = got[0]
            self.last_cpu[key] = got[0]
            cmd = cmdline_of(pid)
            if cmd:  # the latest: Ray's workers retitle themselves after their start
                self.cmdline[key] = cmd

    def run(self) -> None:
        while not self._stop_event.wait(self.interval_s):
            self.sample()

    def stop(self) -> None:
        self._stop_event.set()
        self.join()
        self.sample()

    def by_kind(self) -> dict[str, dict[str, float | int]]:
        cpu: dict[str, float] = defaultdict(float)
        count: dict[str, int] = defaultdict(int)
        me = str(os.getpid())
        for key, last in self.last_cpu.items():
            spent = last - self.start_cpu.get(key, 0.0)
            if key[0] == me or spent <= 0:
                continue
            kind = kind_of(self.cmdline.get(key, ""))
            cpu[kind] += spent
            count[kind] += 1
        order = sorted(cpu, key=lambda k: -cpu[k])
        return {k: {"cpu_s": round(cpu[k], 1), "processes": count[k]} for k in order}


def slowest_tests(output: str, n: int) -> list[dict[str, str | float]]:
    """The first ``n`` rows of pytest's ``--durations`` table: seconds, phase (call, setup, teardown) and test."""
    rows = re.findall(r"^([\d.]+)s (call|setup|teardown)\s+(\S+)$", output, flags=re.MULTILINE)
    return [{"s": float(s), "phase": phase, "test": test} for s, phase, test in rows[:n]]


def _what(pytest_args: list[str], per_test: bool) -> str:
    """What the run measured: the whole suite as `make test` runs it, or the selection ``pytest_args`` make."""
    if per_test:
        selected = f"the tests {' '.join(pytest_args)} selects" if pytest_args else "the whole pytest suite"
        return f"{selected}, one at a time (-n 0), with each test's wall time and the machine's busy CPU meanwhile"
    suite = "the whole pytest suite on every core (pytest-xdist -n auto, as make test runs it)"
    if pytest_args == ["-m", "not slow"]:
        return "the pytest suite without the tests marked slow, on every core (as make test-fast runs it)"
    return f"{suite}, with {' '.join(pytest_args)}" if pytest_args else suite


def per_test_figures(lines: list[str], cores: int) -> dict:
    """The per-test rows `_per_test_busy.py` wrote (JSON lines), most busy CPU first, rounded, with their sum and
    that sum over ``cores``."""
    rows = sorted((json.loads(line) for line in lines if line.strip()), key=lambda r: -r["busy_cpu_s"])
    total = sum(r["busy_cpu_s"] for r in rows)
    return {
        "per_test_busy_cpu_s": round(total, 1),
        "per_test_least_wall_s": round(total / cores, 1),
        "per_test": [
            {"test": r["test"], "wall_s": round(r["wall_s"], 1), "busy_cpu_s": round(r["busy_cpu_s"], 1)} for r in rows
        ],
    }


def per_test_run(rows_file: Path, env: dict[str, str]) -> tuple[list[str], dict[str, str]]:
    """The pytest options and the environment (``env`` plus the plugin's) that run tests one at a time with
    `_per_test_busy.py` appending its rows to ``rows_file``."""
    here = str(Path(__file__).resolve().parent)
    path = os.pathsep.join(filter(None, [here, env.get("PYTHONPATH")]))
    return ["-n", "0", "-p", PLUGIN], {**env, ROWS_ENV: str(rows_file), "PYTHONPATH": path}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--slowest", type=int, default=10, help="how many of the slowest tests to keep")
    parser.add_argument("--interval", type=float, default=0.5, help="seconds between samples of /proc")
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "suite_time.json"))
    parser.add_argument(
        "--per-test", action="store_true", help="one test at a time (-n 0), with each test's busy CPU seconds"
    )
    parser.add_argument("pytest_args", nargs="*", help="passed to pytest after the project's own options")
    args = parser.parse_args()

    cmd = [str(Path(sys.executable).parent / "pytest"), f"--durations={args.slowest}", *args.pytest_args]
    env, rows_file = dict(os.environ), None
    if args.per_test:
        fd, name = tempfile.mkstemp(prefix="per-test-busy-", suffix=".jsonl")
        os.close(fd)  # the plugin opens it to append each row
        rows_file = Path(name)
        options, env = per_test_run(rows_file, env)
        cmd += options
    sampler = Sampler(args.interval)
    sampler.sample(first=True)
    sampler.start()
    cores = os.cpu_count() or 1
    try:
        busy0, t0 = busy_cpu_s(), time.perf_counter()
        proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env=env)
        wall, busy = time.perf_counter() - t0, busy_cpu_s() - busy0
        per_test = per_test_figures(rows_file.read_text().splitlines(), cores) if rows_file is not None else {}
    finally:  # an interrupted run leaves no sampler thread and no rows file behind
        sampler.stop()
        if rows_file is not None:
            rows_file.unlink(missing_ok=True)
    summary = next((line.strip("= ") for line in reversed(proc.stdout.splitlines()) if " in " in line), "")
    write_result(
        {
            "what": _what(args.pytest_args, args.per_test),
            "command": " ".join(["pytest", *cmd[1:]]),
            "returncode": proc.returncode,
            "summary": summary,
            "wall_s": round(wall, 1),
            "goal_wall_s": 600,
            "busy_cpu_s": round(busy, 1),
            "busy_fraction": round(busy / (wall * cores), 3),
            "least_wall_s": round(busy / cores, 1),
            "cpu_s_by_kind": sampler.by_kind(),
            "slowest": slowest_tests(proc.stdout, args.slowest),
            **per_test,
        },
        args.out,
    )
    if proc.returncode != 0:
        print(proc.stdout[-4000:], proc.stderr[-2000:], sep="\n", file=sys.stderr)
        sys.exit(proc.returncode)


if __name__ == "__main__":
    main()
