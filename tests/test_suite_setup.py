"""How the suite itself runs: what `tests/conftest.py` sets up for every pytest-xdist worker."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from helpers import ROOT

BENCHMARKS = ROOT / "benchmarks"


def test_torch_computes_on_this_workers_share_of_the_cores() -> None:
    """conftest sets OMP_NUM_THREADS before any test module imports torch, so torch's thread pool has that size
    (torch imported first would have started one thread per core)."""
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "0"))
    if workers < 2:
        pytest.skip("one process runs the suite: every core is its share")
    import torch

    share = max(1, (os.cpu_count() or 1) // workers)
    assert os.environ["OMP_NUM_THREADS"] == str(share)
    assert torch.get_num_threads() == share


def test_the_end_to_end_tests_are_handed_out_first(request) -> None:
    """conftest orders the collected tests so that every test marked slow comes before every other one (each part in
    its collected order): pytest-xdist hands them out in that order, and the long ones then start early."""
    slow = [item.get_closest_marker("slow") is not None for item in request.session.items]
    assert slow == sorted(slow, reverse=True)


def test_per_test_busy_cpu_counts_a_tests_own_cpu_and_not_less(tmp_path, monkeypatch) -> None:
    """`suite_time.py --per-test` (its pytest plugin, benchmarks/_per_test_busy.py): a test that computes for 0.5 s
    is charged at least the CPU it spent, a test that sleeps 0.5 s at least that wall time, one row each; the rows
    come back most busy first with their sum over the cores."""
    (tmp_path / "test_load.py").write_text(
        "import time\n"
        "def test_computes():\n"
        "    end = time.process_time() + 0.5\n"
        "    while time.process_time() < end: pass\n"
        "def test_sleeps():\n"
        "    time.sleep(0.5)\n"
    )
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    from suite_time import per_test_figures, per_test_run

    rows = tmp_path / "rows.jsonl"
    options, env = per_test_run(rows, dict(os.environ))
    cmd = [sys.executable, "-m", "pytest", "-q", *options, "-p", "no:cacheprovider", "-c", "/dev/null"]
    proc = subprocess.run([*cmd, str(tmp_path)], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    lines = rows.read_text().splitlines()
    got = {row["test"].split("::")[1]: row for row in map(json.loads, lines)}
    assert set(got) == {"test_computes", "test_sleeps"}
    assert got["test_computes"]["busy_cpu_s"] >= 0.45 and got["test_sleeps"]["wall_s"] >= 0.5
    figures = per_test_figures(lines, cores=2)
    busy = [r["busy_cpu_s"] for r in figures["per_test"]]
    assert busy == sorted(busy, reverse=True) and figures["per_test_least_wall_s"] == pytest.approx(
        figures["per_test_busy_cpu_s"] / 2, abs=0.06
    )
