"""Drawing a pose on its frame: the projected model points, the pose axes and the crop box."""

from __future__ import annotations

import cv2
import numpy as np

#: BGR colours: the model, x / y / z axes (red / green / blue), the box.
MODEL_BGR = (80, 220, 255)
AXES_BGR = ((0, 0, 255), (0, 200, 0), (255, 80, 0))
BOX_BGR = (0, 255, 255)


def project_points(points_mm: np.ndarray, P: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Model points (M,3) mm under P (3,4) projected with K (3,3) -> (M,2) px; NaN for points behind the camera."""
    cam = points_mm @ P[:, :3].T + P[:, 3]
    uv = cam @ K.T
    z = uv[:, 2:3]
    return np.where(z > 1e-6, uv[:, :2] / np.where(z > 1e-6, z, 1.0), np.nan)


def _pixel(p: np.ndarray) -> tuple[int, int]:
    return int(round(float(p[0]))), int(round(float(p[1])))


def draw_pose(
    rgb: np.ndarray,
    P: np.ndarray,
    K: np.ndarray,
    model_points: np.ndarray,
    axis_mm: float,
    box: np.ndarray | None = None,
    label: str | None = None,
    max_points: int = 600,
) -> np.ndarray:
    """The frame (H,W,3) RGB as BGR uint8 with the model points under P, the axes (``axis_mm`` long) from the model
    origin, the crop ``box`` and a ``label``."""
    img = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    step = max(1, len(model_points) // max_points)
    uv = project_points(model_points[::step], P, K)
    H, W = img.shape[:2]
    ok = np.isfinite(uv).all(1) & (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
    for p in uv[ok]:
        cv2.circle(img, _pixel(p), 1, MODEL_BGR, -1, cv2.LINE_AA)
    ends = project_points(np.vstack([np.zeros(3), np.eye(3) * axis_mm]), P, K)
    if np.isfinite(ends).all() and np.abs(ends).max() < 1e5:
        for k in range(3):
            cv2.line(img, _pixel(ends[0]), _pixel(ends[k + 1]), AXES_BGR[k], 2, cv2.LINE_AA)
    if box is not None:
        cv2.rectangle(img, _pixel(box[:2]), _pixel(box[2:]), BOX_BGR, 1)
    if label:
        cv2.putText(img, label, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, BOX_BGR, 1, cv2.LINE_AA)
    return img
