"""How the suite itself runs: what `tests/conftest.py` sets up for every pytest-xdist worker."""

from __future__ import annotations

import os

import pytest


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
