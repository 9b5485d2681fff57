"""A pytest plugin for `suite_time.py --per-test`: each test's wall time and the CPU seconds the whole machine was
busy while it ran (its setup, call and teardown, the servers, clusters and subprocesses it started included), as
JSON lines appended to the file ``PICO_PER_TEST_BUSY`` names. The machine's busy time is only one test's own where
one test runs at a time: `suite_time.py` runs pytest with ``-n 0`` for it."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import pytest

TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


def busy_cpu_s() -> float:
    """CPU seconds this machine spent busy since boot (all but idle and iowait), from /proc/stat."""
    values = [int(v) for v in Path("/proc/stat").read_text().splitlines()[0].split()[1:9]]
    return (sum(values) - values[3] - values[4]) * TICK_S


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None):
    wall0, busy0 = time.perf_counter(), busy_cpu_s()
    yield
    row = {"test": item.nodeid, "wall_s": time.perf_counter() - wall0, "busy_cpu_s": busy_cpu_s() - busy0}
    with open(os.environ["PICO_PER_TEST_BUSY"], "a") as f:
        f.write(json.dumps(row) + "\n")
