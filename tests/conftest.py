"""Shared fixtures: a small data set written the way the organisers ship SurgRIPE (not by our generator), and one
from our generator. Helper functions live in helpers.py."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from helpers import write_organisers_layout
from hypothesis import settings

# Property tests: random examples while developing, a fixed (derandomised) set in CI so that a run is repeatable.
settings.register_profile("pico", max_examples=60, deadline=None, derandomize=os.environ.get("CI") == "true")
settings.load_profile("pico")


@pytest.fixture(scope="session")
def organisers_root(tmp_path_factory) -> Path:
    return write_organisers_layout(tmp_path_factory.mktemp("organisers"))


@pytest.fixture(scope="session")
def synth_root(tmp_path_factory) -> Path:
    """A small synthetic data set (LND: 16 TRAIN, 4 TEST, 4 TEST_OCC frames) from our generator."""
    from pico_dist.synth.generator import generate_dataset

    root = tmp_path_factory.mktemp("synth")
    return generate_dataset(root, tools=("LND",), counts={"TRAIN": 16, "TEST": 4, "TEST_OCC": 4}, progress=False)
