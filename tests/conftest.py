"""Shared fixtures: a small data set written the way the organisers ship SurgRIPE (not by our generator), and one
from our generator. Helper functions live in helpers.py."""

from __future__ import annotations

import os
import pickle
import re
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import pytest
from filelock import FileLock
from helpers import write_organisers_layout, write_someone_elses_set
from hypothesis import settings

T = TypeVar("T")


def _share_the_cores_among_xdist_workers() -> None:
    """Each pytest-xdist worker computes on its share of the cores (cores // workers, at least 1). Left alone, torch
    and OpenMP in every worker use every core: ``-n auto`` then runs more busy threads than cores, and OpenMP's
    threads spin while they wait for one another, which costs CPU time the other worker needed. Set here, before
    any test module imports torch, so that its thread pool starts at that size (tested); a command a test runs
    inherits it (`helpers.run` runs commands on one thread anyway)."""
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "0"))
    if workers >= 2:
        os.environ.setdefault("OMP_NUM_THREADS", str(max(1, (os.cpu_count() or 1) // workers)))


_share_the_cores_among_xdist_workers()

# Property tests: random examples while developing, a fixed (derandomised) set in CI so that a run is repeatable.
settings.register_profile("pico", max_examples=60, deadline=None, derandomize=os.environ.get("CI") == "true")
settings.load_profile("pico")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The end-to-end tests (marked ``slow``) first, each group otherwise in its collected order. pytest-xdist hands
    the tests out in this order (its groups of many tests before single ones), so the minutes-long tests start early
    and the short ones fill in at the end: a long test handed out last would keep one worker busy while the other
    has nothing left to do. The same order on every worker (xdist checks it)."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)


def built_once(tmp_path_factory, name: str, build: Callable[[Path], T]) -> T:
    """``build(folder)`` once for the whole run, whichever pytest-xdist worker asks first: the others wait for it
    (a file lock) and get the same result back (pickled beside the folder). A fixture of files that no test
    changes is then made once, not once per worker."""
    shared = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        shared = shared.parent  # the run's folder, above each worker's own
    folder, result = shared / f"once-{name}", shared / f"once-{name}.pickle"
    with FileLock(shared / f"once-{name}.lock"):
        if result.is_file():
            return pickle.loads(result.read_bytes())
        shutil.rmtree(folder, ignore_errors=True)  # left by a build that failed
        folder.mkdir()
        made = build(folder)
        result.write_bytes(pickle.dumps(made))
        return made


@pytest.fixture(scope="session")
def organisers_root(tmp_path_factory) -> Path:
    return write_organisers_layout(tmp_path_factory.mktemp("organisers"))


@pytest.fixture
def someone_elses_set(tmp_path) -> Path:
    """A folder holding files nobody here wrote (an MBF set, say): a refused write leaves it byte-identical."""
    return write_someone_elses_set(tmp_path / "theirs")


@pytest.fixture(scope="session")
def synth_root(tmp_path_factory) -> Path:
    """A small synthetic data set (LND: 16 TRAIN, 4 TEST, 4 TEST_OCC frames) from our generator."""
    from pico_dist.synth.generator import generate_dataset

    def build(folder: Path) -> Path:
        return generate_dataset(folder, tools=("LND",), counts={"TRAIN": 16, "TEST": 4, "TEST_OCC": 4}, progress=False)

    return built_once(tmp_path_factory, "synth", build)


# ---------------------------------------------------------------- the real-time path (tests/realtime.py)


@pytest.fixture(scope="session")
def random_checkpoint(synth_root, tmp_path_factory) -> Path:
    """A random-init ResNet-18 (64 px, the demo's crop options) saved as training saves a checkpoint."""
    from realtime import random_checkpoint

    return built_once(tmp_path_factory, "ckpt", lambda folder: random_checkpoint(synth_root, folder / "best.pt"))


@pytest.fixture(scope="session")
def trained_detector(synth_root, tmp_path_factory):
    """The crop detector trained on synth_root's TRAIN frames (a DetectorReport)."""
    from realtime import trained_detector

    return built_once(tmp_path_factory, "detector", lambda folder: trained_detector(synth_root, folder))


@pytest.fixture(scope="session")
def exported_model(random_checkpoint, trained_detector, tmp_path_factory):
    """random_checkpoint exported with INT8 and the trained detector (an ExportReport; its folder is model_dir)."""
    from realtime import exported

    return built_once(
        tmp_path_factory, "export", lambda folder: exported(random_checkpoint, trained_detector.path, folder)
    )


# ---------------------------------------------------------------- tracking servers (tests/servers.py)


@pytest.fixture(scope="session")
def postgres():
    """One PostgreSQL server for the session (each MLflow server gets a database of its own); skips, saying why in one
    line, where PostgreSQL's binaries are missing."""
    from servers import NO_POSTGRES, PostgresServer, postgres_available

    if not postgres_available():
        pytest.skip(NO_POSTGRES)
    with PostgresServer() as pg:
        yield pg


@pytest.fixture
def mlflow_postgres(postgres, tmp_path):
    """A real MLflow server on a fresh PostgreSQL database (the store of docker/ and k8s/); yields it started."""
    from servers import mlflow_server

    with mlflow_server(tmp_path / "mlflow", "postgresql", postgres) as server:
        yield server


@pytest.fixture(scope="session")
def shared_mlflow(postgres, tmp_path_factory):
    """One real MLflow server on PostgreSQL for the session (of this xdist worker): the tests that only log runs and
    read them back share it, each in an experiment of its own (`mlflow_experiment`), as a team's server holds
    everyone's experiments. Tests that stop, kill or configure a server start their own (`mlflow_postgres`)."""
    from servers import mlflow_server

    with mlflow_server(tmp_path_factory.mktemp("mlflow-shared"), "postgresql", postgres) as server:
        yield server


@pytest.fixture
def mlflow_experiment(request) -> str:
    """An MLflow experiment name no other test uses: the test's own name."""
    return "test-" + re.sub(r"[^A-Za-z0-9_.-]+", "-", request.node.name).strip("-")
