"""Pure geometry shared by every other module: rotations, pinhole camera, crop-relative pose encoding (and the
network's length unit it encodes z in).

The names below are imported lazily (PEP 562), so that ``pico_dist.geometry.so3`` (numpy only) can be imported
by the data reader and the metrics without importing torch.

Layer: foundation. May import: nothing.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS: dict[str, str] = {
    "apply_affine_2d": "camera",
    "back_project": "camera",
    "crop_K": "camera",
    "crop_affine": "camera",
    "project": "camera",
    "transform_points": "camera",
    "compose_pose": "pose_encoding",
    "crop_decoding": "pose_encoding",
    "crop_frame": "pose_encoding",
    "crop_resize_ratio": "pose_encoding",
    "crop_rotation": "pose_encoding",
    "ray_rotation": "pose_encoding",
    "decode_pose": "pose_encoding",
    "decode_translation": "pose_encoding",
    "encode_pose": "pose_encoding",
    "encode_translation": "pose_encoding",
    "network_rotation": "pose_encoding",
    "predicted_pose": "pose_encoding",
    "geodesic_angle": "rotations",
    "is_rotation": "rotations",
    "matrix_to_rotation_6d": "rotations",
    "project_to_so3": "rotations",
    "rotation_6d_to_matrix": "rotations",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
