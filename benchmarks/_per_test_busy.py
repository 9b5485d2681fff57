"""A pytest plugin for `suite_time.py --per-test`: each test's wall time and the CPU seconds the whole machine was
busy while it ran (its setup, call and teardown, the servers, clusters and subprocesses it started included), as
JSON lines appended to the file that ``PICO_PER_TEST_BUSY`` (`suite_time.ROWS_ENV`) names. The machine's busy time
is only one test's own where one test runs at a time: `suite_time.py` runs pytest with ``-n 0`` for it."""

from __future__ import annotations

import json
import os
import time

import pytest
from suite_time import ROWS_ENV, busy_cpu_s


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None):
    wall0, busy0 = time.perf_counter(), busy_cpu_s()
    yield
    row = {"test": item.nodeid, "wall_s": time.perf_counter() - wall0, "busy_cpu_s": busy_cpu_s() - busy0}
    with open(os.environ[ROWS_ENV], "a") as f:
        f.write(json.dumps(row) + "\n")
