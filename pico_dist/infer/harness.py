"""The organisers' evaluation harness (github.com/CVRS-Hamlyn/SurgRIPETest): an ``Estimator`` for its ``run.py``.

Their ``run.py`` does ``from estimator import Estimator``, builds ``Estimator()`` with no arguments and calls
``predict(image_path)`` per TEST frame, expecting the 3x4 [R|t] pose in the ground truth's format. Put a file
``estimator.py`` beside their ``run.py`` holding ``from pico_dist.infer.harness import Estimator`` and run::

    PICO_MODEL_DIR=runs/demo/export python run.py --path /data/SurgRIPE/LND/TEST --type l --spath results

``PICO_MODEL_DIR`` names a folder written by `pico-dist export`; ``PICO_PRECISION`` (auto | fp32 | int8) and
``PICO_THREADS`` are optional.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pico_dist.infer.frames import read_frame
from pico_dist.infer.runtime import PoseRuntime

MODEL_DIR_ENV = "PICO_MODEL_DIR"


class Estimator:
    """``Estimator()`` loads the model named by ``$PICO_MODEL_DIR``; ``predict(image_path)`` -> (3,4) float64."""

    def __init__(self) -> None:
        model_dir = os.environ.get(MODEL_DIR_ENV)
        if not model_dir:
            raise OSError(f"{MODEL_DIR_ENV} is not set: point it at a folder written by `pico-dist export`")
        threads = os.environ.get("PICO_THREADS")
        self.runtime = PoseRuntime(
            model_dir, os.environ.get("PICO_PRECISION", "auto"), int(threads) if threads else None
        )

    def predict(self, image_path: str | os.PathLike) -> np.ndarray:
        """The 3x4 camera pose [R|t] (t in mm) of the tool in one image file."""
        frame = read_frame(Path(image_path))
        if frame.rgb is None:
            raise ValueError(frame.error)
        return self.runtime.estimate([frame.rgb])[0].P.astype(np.float64)
