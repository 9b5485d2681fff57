"""Facts of the SurgRIPE data set that the organisers' evaluation code fixes (docs/design/data.md)."""

from __future__ import annotations

import numpy as np

TOOLS: tuple[str, ...] = ("LND", "MBF")
SPLITS: tuple[str, ...] = ("TRAIN", "TEST", "TEST_OCC")

IMAGE_WIDTH_PX = 960
IMAGE_HEIGHT_PX = 540

#: Official model diameters (bounding-box diagonal of joint.npy), mm.
OFFICIAL_DIAMETER_MM: dict[str, float] = {
    "LND": 16.242301839504098,
    "MBF": 19.853339564602752,
}

#: Intrinsics used by the official evaluation (distortion zero): fx, fy, cx, cy in px.
OFFICIAL_INTRINSICS: dict[str, tuple[float, float, float, float]] = {
    "LND": (818.0454, 815.9985, 476.3116, 298.1767),
    "MBF": (817.2734, 816.8086, 408.2818, 288.1883),
}


def official_K(tool: str) -> np.ndarray:
    """Official camera matrix K (3,3) of `tool`, px."""
    if tool not in OFFICIAL_INTRINSICS:
        raise KeyError(f"no official intrinsics for tool {tool!r}; known: {sorted(OFFICIAL_INTRINSICS)}")
    fx, fy, cx, cy = OFFICIAL_INTRINSICS[tool]
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
