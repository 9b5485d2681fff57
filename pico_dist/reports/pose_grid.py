"""Pose axes drawn on image crops: a grid of validation crops with the predicted and the true pose, for a person
to see what the network does (logged to MLflow every few epochs).

Pure functions of arrays (numpy + OpenCV drawing): images (H,W,3) uint8 RGB, poses (3,4) ``[R|t]`` mm mapping model
points into the camera frame, K (3,3) px of the image they are drawn on (the crop's K), OpenCV's pixel-centre
convention (pixel ``i`` is centred at ``u = i``). The axes are the model frame's x (red), y (green) and z (blue)
from the model origin; the prediction is drawn thick with filled tips, the truth thin with ring tips.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from pico_dist.metrics.pose import rot_error_deg, trans_error_mm

#: RGB colours of the x, y and z axes.
AXIS_COLOURS: tuple[tuple[int, int, int], ...] = ((230, 40, 40), (40, 200, 40), (60, 110, 255))
LEGEND = "thick/dot: predicted  thin/ring: true  x red y green z blue"


def project_axes(pose: np.ndarray, K: np.ndarray, length_mm: float) -> np.ndarray:
    """(4,2) px: the projections of the model origin and of the tips of its x, y, z axes (``length_mm`` long) under
    ``pose`` (3,4) with ``K`` (3,3). A point at or behind the camera (z <= 0) is NaN."""
    pts = np.vstack([np.zeros(3), np.eye(3) * length_mm])  # (4,3) model frame, mm
    cam = pts @ pose[:, :3].T + pose[:, 3]
    uvw = cam @ K.T
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = uvw[:, :2] / uvw[:, 2:3]
    uv[cam[:, 2] <= 0] = np.nan
    return uv


def resize_K(K: np.ndarray, sx: float, sy: float | None = None) -> np.ndarray:
    """K (3,3) of an image resized by ``sx`` horizontally and ``sy`` (default ``sx``) vertically (pixel centres:
    ``u' = (u + 0.5)·sx − 0.5``)."""
    sy = sx if sy is None else sy
    A = np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])
    return A @ K


def _point(uv: np.ndarray) -> tuple[int, int] | None:
    if not np.all(np.isfinite(uv)) or np.any(np.abs(uv) > 1e5):
        return None
    return int(round(uv[0])), int(round(uv[1]))


def draw_pose_axes(
    image: np.ndarray, pose: np.ndarray, K: np.ndarray, length_mm: float, thickness: int = 2, filled: bool = True
) -> np.ndarray:
    """A copy of ``image`` (H,W,3) uint8 with the pose's axes drawn (origin to each tip, `AXIS_COLOURS`); a tip
    is a filled dot (``filled``) or a ring. Axes behind the camera are left out."""
    out = np.ascontiguousarray(image, dtype=np.uint8).copy()
    uv = project_axes(pose, K, length_mm)
    origin = _point(uv[0])
    if origin is None:
        return out
    radius = max(2, thickness + 1)
    for tip_uv, colour in zip(uv[1:], AXIS_COLOURS, strict=True):
        tip = _point(tip_uv)
        if tip is None:
            continue
        cv2.line(out, origin, tip, colour, thickness, cv2.LINE_AA)
        cv2.circle(out, tip, radius, colour, -1 if filled else 1, cv2.LINE_AA)
    return out


def pose_tile(
    image: np.ndarray,
    P_pred: np.ndarray,
    P_gt: np.ndarray,
    K: np.ndarray,
    length_mm: float,
    size: int = 192,
    label: str | None = None,
) -> np.ndarray:
    """One crop (H,W,3) uint8 resized to (size,size) with the true axes (thin, rings) and the predicted axes (thick,
    dots) drawn with its K (3,3), and ``label`` written in the top-left corner. Returns (size,size,3) uint8."""
    h, w = image.shape[:2]
    tile = cv2.resize(np.ascontiguousarray(image, dtype=np.uint8), (size, size), interpolation=cv2.INTER_LINEAR)
    K_tile = resize_K(K, size / w, size / h)
    tile = draw_pose_axes(tile, P_gt, K_tile, length_mm, thickness=1, filled=False)
    tile = draw_pose_axes(tile, P_pred, K_tile, length_mm, thickness=2, filled=True)
    if label:
        cv2.putText(tile, label, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(tile, label, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    return tile


def pose_error_labels(P_pred: np.ndarray, P_gt: np.ndarray) -> list[str]:
    """Per frame of (N,3,4) poses: ``"<rot> deg <trans> mm"``, the official rotation and translation errors."""
    rot = rot_error_deg(P_pred[:, :, :3], P_gt[:, :, :3])
    trans = trans_error_mm(P_pred[:, :, 3], P_gt[:, :, 3])
    return [f"{r:.1f} deg {t:.1f} mm" for r, t in zip(rot, trans, strict=True)]


def pose_grid(
    images: np.ndarray | Sequence[np.ndarray],
    P_pred: np.ndarray,
    P_gt: np.ndarray,
    K: np.ndarray,
    length_mm: float | np.ndarray,
    cols: int = 4,
    tile: int = 192,
    labels: Sequence[str] | None = None,
) -> np.ndarray:
    """A grid of `pose_tile` s: images N × (H,W,3) uint8, poses (N,3,4) mm, K (N,3,3) px of each image,
    ``length_mm`` the axis length (scalar or (N,)), ``labels`` per tile (default `pose_error_labels`). Rows of
    ``cols`` tiles (the last row padded black) above a one-line legend. Returns (rows·tile + 20, cols·tile, 3)
    uint8 RGB."""
    n = len(images)
    if not (len(P_pred) == len(P_gt) == len(K) == n) or n == 0:
        raise ValueError(f"pose_grid: {n} images, {len(P_pred)} predicted, {len(P_gt)} true poses, {len(K)} K")
    lengths = np.broadcast_to(np.asarray(length_mm, dtype=np.float64), (n,))
    labels = list(labels) if labels is not None else pose_error_labels(np.asarray(P_pred), np.asarray(P_gt))
    cols = min(cols, n)
    rows = -(-n // cols)
    legend_h = 20
    grid = np.zeros((rows * tile + legend_h, cols * tile, 3), np.uint8)
    for i in range(n):
        r, c = divmod(i, cols)
        grid[r * tile : (r + 1) * tile, c * tile : (c + 1) * tile] = pose_tile(
            images[i], P_pred[i], P_gt[i], K[i], float(lengths[i]), tile, labels[i]
        )
    cv2.putText(grid, LEGEND, (4, rows * tile + 14), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (255, 255, 255), 1, cv2.LINE_AA)
    return grid
