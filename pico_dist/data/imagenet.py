"""The ImageNet statistics that the networks' inputs are normalised with, ``(rgb / 255 - mean) / std`` per channel:
the pose network's crops (`pico_dist.data.dataset`, `pico_dist.data.photometric`) and the detector's frames
(`pico_dist.detect.model`). Numpy only, so that a module needing the two constants imports nothing else."""

from __future__ import annotations

import numpy as np

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)
