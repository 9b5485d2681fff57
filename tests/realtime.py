"""Helpers for the real-time path's tests (export, detector, infer): a random-init checkpoint as training writes one,
a detector trained on the fixture, an exported folder. The session fixtures in conftest.py build each once."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

import torch

from pico_dist.detect.detector import DetectorConfig
from pico_dist.detect.train import DetectorReport, train_detector
from pico_dist.export.pipeline import ExportOptions, ExportReport, export_checkpoint
from pico_dist.models import PICO
from pico_dist.train.checkpoint import save_checkpoint
from pico_dist.train.config import load_config

ROOT = Path(__file__).resolve().parents[1]

#: The demo's crop options (square, scale-invariant z, allocentric) on the smoke config (ResNet-18, 64 px).
CROP_OVERRIDES = ("data.square=true", "data.scale_invariant_z=true", "data.allocentric=true")

#: Enough for the fixture's 16 TRAIN frames to give a usable box (tests/test_detector.py asserts the IoU).
TEST_DETECTOR = DetectorConfig(epochs=40, batch_size=4, lr=5e-3, val_fraction=0.0)


@contextlib.contextmanager
def one_thread() -> Iterator[None]:
    """Torch on one intra-op thread: on this shared 2-core machine two threads made the detector's training steps
    up to 10x slower (each waits for the other while it is descheduled); the subprocess tests use one too."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def random_checkpoint(data_root: Path, path: Path, rotation: str = "9d", seed: int = 0) -> Path:
    """A checkpoint as training writes it (``model`` and ``config``) of a random-init PICO on the smoke config."""
    overrides = [f"data.root={data_root}", f"data.cache_dir={path.parent / 'cache'}", f"model.rotation={rotation}"]
    cfg = load_config(ROOT / "configs" / "smoke.yaml", [*overrides, *CROP_OVERRIDES])
    torch.manual_seed(seed)
    model = PICO(cfg.model.encoder, None, cfg.model.rotation)
    return save_checkpoint(path, {"model": model.state_dict(), "config": cfg.to_dict()})


def trained_detector(data_root: Path, out_dir: Path) -> DetectorReport:
    with one_thread():
        return train_detector(data_root, "LND", out_dir, TEST_DETECTOR, progress=False)


def exported(checkpoint: Path, detector: Path, out_dir: Path) -> ExportReport:
    """The checkpoint exported with INT8 (calibrated on 8 TRAIN crops) and the detector, parity on 4 TEST frames."""
    opts = ExportOptions(
        detector=str(detector), int8=True, parity_frames=4, calibration_frames=8, threads=1, progress=False
    )
    with one_thread():
        return export_checkpoint(checkpoint, out_dir, opts)
