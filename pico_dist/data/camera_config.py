"""The schema of a split's ``config.yaml`` (docs/design/data.md), written once with pydantic.

```
cam:
  camera_matrix:  {rows: 3, cols: 3, data: [9 numbers]}   K (3,3) row-major, px; an ``!!opencv-matrix`` or a bare
                                                          list of 9 numbers reads the same
  dist_coeff:     null | {data: [...]} | [...]            OpenCV order (k1, k2, p1, p2[, k3 ...]); null: none
  image_width:    W  (optional, px)                       the frame size K was calibrated for; give both or neither
  image_height:   H  (optional, px)
dataset:
  3d_model:       joint.npy                               the model points' file beside config.yaml (default)
```
The organisers' files hold no image size: without ``image_width``/``image_height`` every check of an image's size
against K's is skipped (only the principal point is checked against the images' own size, by ``check-data``).
Keys the reader does not use are ignored. Every number must be finite; K must have positive focal lengths and last
row ``[0, 0, 1]`` (`check_K`). `parse_camera` raises pydantic's ``ValidationError``; `schema_problems` turns it into
``<dotted key>: <what is wrong>`` lines, which the reader (`pico_dist.data.surgripe.read_camera`) prefixes with the
file's path.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import (
    AllowInfNan,
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    ValidationError,
    field_validator,
    model_validator,
)

#: A finite number (an integer is accepted; a string, a boolean, NaN or infinity is not).
FiniteFloat = Annotated[float, Strict(), AllowInfNan(False)]
#: A positive integer (px); a string or a float is not accepted.
PositiveInt = Annotated[int, Strict(), Field(gt=0)]

DEFAULT_MODEL_FILE = "joint.npy"


def check_K(K: np.ndarray, image_size: tuple[int, int] | None = None) -> list[str]:
    """Problems with intrinsics K (3,3) px: finite, positive focal lengths, zero lower triangle, last row [0,0,1],
    and (with ``image_size`` (W, H) px) the principal point inside the image."""
    if not np.all(np.isfinite(K)):
        return ["K has non-finite values"]
    problems = []
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        problems.append(f"K focal lengths must be positive, got fx={K[0, 0]:g} fy={K[1, 1]:g}")
    if not np.allclose(K[2], [0, 0, 1]) or abs(K[1, 0]) > 1e-9:
        problems.append(f"K is not an upper-triangular camera matrix with last row [0,0,1]: {K.tolist()}")
    if image_size is not None:
        W, H = image_size
        if not (0 <= K[0, 2] <= W and 0 <= K[1, 2] <= H):
            problems.append(f"K principal point ({K[0, 2]:.1f}, {K[1, 2]:.1f}) lies outside the {W}x{H} image")
    return problems


class _Section(BaseModel):
    """A mapping of config.yaml: unknown keys ignored, values never coerced from strings."""

    model_config = ConfigDict(extra="ignore", frozen=True, populate_by_name=True)


class Matrix(_Section):
    """A matrix node: ``{rows, cols, dt, data}`` (OpenCV), ``{data}``, or a bare list of numbers (its data)."""

    rows: PositiveInt | None = None
    cols: PositiveInt | None = None
    dt: str | None = None
    data: list[FiniteFloat]

    @model_validator(mode="before")
    @classmethod
    def _bare_list(cls, value: Any) -> Any:
        if isinstance(value, list):
            return {"data": value}
        if not isinstance(value, dict):
            raise ValueError(f"should be a list of numbers or a matrix {{rows, cols, data}}, got {_shown(value)}")
        return value

    @model_validator(mode="after")
    def _rows_times_cols(self) -> Matrix:
        if self.rows is not None and self.cols is not None and self.rows * self.cols != len(self.data):
            raise ValueError(f"rows x cols = {self.rows}x{self.cols} but data has {len(self.data)} values")
        return self


class CameraMatrix(Matrix):
    """K: 9 numbers, row-major, px, a valid pinhole matrix (`check_K`)."""

    @field_validator("data")
    @classmethod
    def _nine_values(cls, data: list[float]) -> list[float]:
        if len(data) != 9:
            raise ValueError(f"has {len(data)} values, expected 9 (row-major 3x3)")
        problems = check_K(np.asarray(data, dtype=np.float64).reshape(3, 3))
        if problems:
            raise ValueError("; ".join(problems))
        return data


class CamSection(_Section):
    """``cam``: K, distortion, and the frame size (W, H) px K was calibrated for (optional)."""

    camera_matrix: CameraMatrix
    dist_coeff: Matrix | None = None
    image_width: PositiveInt | None = None
    image_height: PositiveInt | None = None

    @model_validator(mode="after")
    def _image_size(self) -> CamSection:
        if (self.image_width is None) != (self.image_height is None):
            raise ValueError("give both image_width and image_height (px), or neither")
        if self.image_width is not None and self.image_height is not None:
            K = np.asarray(self.camera_matrix.data, dtype=np.float64).reshape(3, 3)
            problems = check_K(K, (self.image_width, self.image_height))
            if problems:
                raise ValueError("; ".join(problems))
        return self


class DatasetSection(_Section):
    """``dataset``: the 3D model's file name (``3d_model``), beside config.yaml."""

    model_file: Annotated[str, Strict(), Field(min_length=1)] | None = Field(None, alias="3d_model")


class CameraFile(_Section):
    """The whole config.yaml."""

    cam: CamSection
    dataset: DatasetSection | None = None


@dataclass(frozen=True)
class Camera:
    """A validated config.yaml: K (3,3) px, distortion coefficients (D,) or None, the 3D model's file name, the
    frame size (W, H) px K was calibrated for (None: not stated, size checks skipped) and the file it came from."""

    K: np.ndarray
    dist_coeff: np.ndarray | None
    model_file: str
    image_size: tuple[int, int] | None
    source: Path | None = None


def parse_camera(cfg: object, source: Path | None = None) -> Camera:
    """The nested mapping of a config.yaml (read from ``source``) -> `Camera`; raises pydantic's ``ValidationError``
    when malformed."""
    parsed = CameraFile.model_validate(cfg)
    cam = parsed.cam
    dist = None if cam.dist_coeff is None else np.asarray(cam.dist_coeff.data, dtype=np.float64)
    model = (parsed.dataset.model_file if parsed.dataset else None) or DEFAULT_MODEL_FILE
    size = None
    if cam.image_width is not None and cam.image_height is not None:
        size = (cam.image_width, cam.image_height)
    return Camera(np.asarray(cam.camera_matrix.data, dtype=np.float64).reshape(3, 3), dist, model, size, source)


def schema_problems(error: ValidationError) -> list[str]:
    """One ``<dotted key>: <what is wrong>`` per error of a config.yaml (``data[3]`` for list items)."""
    return [_problem(e) for e in error.errors(include_url=False)]


def _problem(e: Any) -> str:
    key = _dotted(e["loc"])
    if e["type"] == "missing":
        return f"{key}: missing key"
    if not e["loc"]:
        return f"expected a mapping with a cam: section, got {_shown(e['input'])}"
    if e["type"] == "model_type":
        return f"{key}: should be a mapping of keys, got {_shown(e['input'])}"
    if e["type"] == "value_error":
        return f"{key}: {str(e['msg']).removeprefix('Value error, ')}"
    what = str(e["msg"]).removeprefix("Input ")
    return f"{key}: {what}, got {_shown(e['input'])}"


def _dotted(loc: tuple[str | int, ...]) -> str:
    """('cam', 'camera_matrix', 'data', 3) -> 'cam.camera_matrix.data[3]'."""
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _shown(value: object, limit: int = 60) -> str:
    """A value as repr, shortened to ``limit`` characters."""
    text = f"a {type(value).__name__}" if isinstance(value, dict | list) and len(repr(value)) > limit else repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."
