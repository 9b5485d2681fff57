"""``model.json``: everything the real-time path needs to know beside the ONNX files.

Written by `pico-dist export` (`pico_dist.export`) next to ``pose.onnx`` (and ``pose_int8.onnx``, ``detector.onnx``,
``model_points.npy``); read by `pico_dist.infer`. A crop is built exactly as in training: the detector's box plus
``margin_px`` each side (squared when ``square``), resized to ``image_size``; the image is RGB, scaled to [0, 1] and
normalised with ``mean``/``std`` per channel, NCHW. The graph's outputs are decoded beside it by
`pico_dist.geometry.pose_encoding.predicted_pose` with the flags below and the camera matrix ``K``.
"""

from __future__ import annotations

import json
from dataclasses import MISSING, asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

SPEC_FILE = "model.json"
FORMAT_VERSION = 1

#: The camera convention of ``K`` and of the poses the path outputs (SurgRIPE's, docs/design/data.md).
K_CONVENTION = (
    "OpenCV pinhole, K (3x3, row-major) of the full frame in px, distortion zero; x_cam = R x_model + t, t in mm; "
    "pixel centres at integer coordinates, crop boxes (x0, y0, x1, y1) are pixel edges"
)


@dataclass(frozen=True)
class DetectorSpec:
    """The exported detector (``detector.onnx``): input the frames resized (bilinear) to (B,input_height,input_width,3)
    uint8 RGB, output the joint probability map (B,1,H/stride,W/stride); cells above ``threshold`` are the joint."""

    file: str = "detector.onnx"
    input_width: int = 256
    input_height: int = 144
    output_stride: int = 4
    threshold: float = 0.5
    join_px: int = 3
    iou: dict[str, dict[str, float]] = field(default_factory=dict)

    @property
    def input_size(self) -> tuple[int, int]:
        return (self.input_width, self.input_height)


@dataclass(frozen=True)
class ModelSpec:
    """The pose network's contract: its files, crop, normalisation, output decoding and camera."""

    tool: str
    encoder: str
    rotation: str  # 9d: the graph gives rot_raw (B,9), projected by SVD beside it; 6d: the graph gives R (B,3,3)
    image_size: int
    margin_px: float
    square: bool
    scale_invariant_z: bool
    allocentric: bool
    K: list[list[float]]
    diameter_mm: float
    pose_file: str = "pose.onnx"
    pose_int8_file: str | None = None
    model_points_file: str = "model_points.npy"
    input_name: str = "image"
    output_names: tuple[str, ...] = ("rot_raw", "xy", "z")
    mean: tuple[float, float, float] = (0.485, 0.456, 0.406)
    std: tuple[float, float, float] = (0.229, 0.224, 0.225)
    channel_order: str = "RGB"
    K_convention: str = K_CONVENTION
    detector: DetectorSpec | None = None
    run_id: str | None = None
    checkpoint: str | None = None
    format_version: int = FORMAT_VERSION

    @property
    def K_array(self) -> np.ndarray:
        return np.asarray(self.K, dtype=np.float64)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def write_spec(spec: ModelSpec, model_dir: str | Path) -> Path:
    path = Path(model_dir) / SPEC_FILE
    path.write_text(json.dumps(spec.to_dict(), indent=2) + "\n")
    return path


def read_spec(model_dir: str | Path) -> ModelSpec:
    """The `ModelSpec` of an exported model folder; one-line errors naming ``model.json`` and what is wrong."""
    path = Path(model_dir) / SPEC_FILE
    if not Path(model_dir).is_dir():
        raise FileNotFoundError(f"{model_dir}: model folder does not exist (write one with `pico-dist export`)")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: model.json is missing (not a folder written by `pico-dist export`)")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e.msg} at line {e.lineno})") from e
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a JSON object, got {type(data).__name__}")
    if data.get("format_version") != FORMAT_VERSION:
        raise ValueError(
            f"{path}: format_version {data.get('format_version')!r}, this pico_dist reads {FORMAT_VERSION}"
        )
    known = {f.name for f in fields(ModelSpec)}
    missing = sorted(f.name for f in fields(ModelSpec) if f.default is MISSING and f.name not in data)
    if missing:
        raise ValueError(f"{path}: missing keys {missing}")
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(f"{path}: unknown keys {unknown}")
    try:
        spec = _build(data)
    except TypeError as e:
        raise ValueError(f"{path}: {e}") from e
    K = spec.K_array
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise ValueError(f"{path}: K must be a finite 3x3 matrix, got shape {K.shape}")
    return spec


def _build(data: dict[str, Any]) -> ModelSpec:
    """A ModelSpec from its JSON form (lists back to tuples, the detector section to a DetectorSpec)."""
    detector = data.get("detector")
    values = {**data, "detector": DetectorSpec(**detector) if detector else None}
    for key in ("output_names", "mean", "std"):
        if key in values:
            values[key] = tuple(values[key])
    return ModelSpec(**values)
