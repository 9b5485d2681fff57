"""Pinhole camera: transform, project, back-project, and K under crop + resize.

Pixel convention (OpenCV): the centre of pixel column ``i`` is at ``u = i``; pixel ``i`` spans
``[i - 0.5, i + 0.5]``. A crop box ``(x0, y0, x1, y1)`` names pixel *edges* in the same frame shifted by
0.5: it covers the pixels ``x0 <= i < x1`` (integers or not), i.e. the continuous span
``[x0 - 0.5, x1 - 0.5]``. Units: points in mm, image coordinates in px.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

ArrayLike = Tensor | np.ndarray


def transform_points(R: Tensor, t: Tensor, X: Tensor) -> Tensor:
    """``R X + t``: R (...,3,3), t (...,3), X (...,N,3) model points mm -> (...,N,3) camera points mm."""
    return X @ R.transpose(-1, -2) + t.unsqueeze(-2)


def project(X_cam: Tensor, K: Tensor, eps: float = 1e-9) -> Tensor:
    """Perspective projection of camera points X_cam (...,N,3) mm with K (...,3,3) -> uv (...,N,2) px."""
    x = X_cam @ K.transpose(-1, -2)
    return x[..., :2] / x[..., 2:3].clamp_min(eps)


def back_project(uv: Tensor, z: Tensor, K: Tensor) -> Tensor:
    """Inverse of `project` at known depth: uv (...,N,2) px, z (...,N) mm, K (...,3,3) -> X_cam (...,N,3)."""
    ones = torch.ones_like(uv[..., :1])
    rays = torch.cat([uv, ones], dim=-1) @ torch.linalg.inv(K).transpose(-1, -2)
    return rays * z.unsqueeze(-1)


def crop_affine(box: ArrayLike, out_size: tuple[int, int]) -> np.ndarray:
    """The 3x3 map from full-image pixel coordinates to crop pixel coordinates.

    ``box`` = (x0, y0, x1, y1) pixel edges (see module doc), ``out_size`` = (W, H) of the resized crop.
    ``u' = s_x (u + 0.5 - x0) - 0.5`` with ``s_x = W / (x1 - x0)`` — exactly what ``cv2.warpAffine``
    with this matrix (and ``cv2.resize``) does with pixel centres.
    """
    x0, y0, x1, y1 = (float(v) for v in np.asarray(box, dtype=np.float64).reshape(4))
    if not (x1 > x0 and y1 > y0):
        raise ValueError(f"crop box must have x1 > x0 and y1 > y0, got {(x0, y0, x1, y1)}")
    W, H = out_size
    sx, sy = W / (x1 - x0), H / (y1 - y0)
    return np.array(
        [[sx, 0.0, sx * (0.5 - x0) - 0.5], [0.0, sy, sy * (0.5 - y0) - 0.5], [0.0, 0.0, 1.0]], dtype=np.float64
    )


def crop_K(K: ArrayLike, box: ArrayLike, out_size: tuple[int, int]) -> np.ndarray:
    """Intrinsics of the crop ``box`` resized to ``out_size`` = (W, H): ``A @ K`` with A = `crop_affine`."""
    return crop_affine(box, out_size) @ np.asarray(K, dtype=np.float64)


def apply_affine_2d(A: Tensor, uv: Tensor) -> Tensor:
    """Apply a 3x3 affine A (...,3,3) to image points uv (...,N,2)."""
    return uv @ A[..., :2, :2].transpose(-1, -2) + A[..., :2, 2].unsqueeze(-2)
