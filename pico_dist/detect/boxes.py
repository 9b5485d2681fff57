"""From the detector's probability map to crop boxes: candidates, the most confident one, IoU.

Pure numpy + OpenCV, shared by the PyTorch detector (`pico_dist.detect.detector`), the ONNX runtime path
(`pico_dist.infer`) and the detector's evaluation, so that every path turns a map into a box the same way.

Boxes are ``(x0, y0, x1, y1)`` pixel edges of the full frame (`pico_dist.geometry.camera`): a box covers the pixels
``x0 <= i < x1``. The detector sees the frame resized to its input size; an edge at ``e`` in that input is the
edge ``e / s`` of the frame (``s`` the resize factor of that axis), the convention of ``cv2.resize``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pico_dist.data.crop import square_box


@dataclass(frozen=True)
class Candidate:
    """One connected region of the thresholded map: ``box`` (4,) full-frame pixel edges (tight, no margin),
    ``confidence`` in [0,1] (the region's peak probability), ``area_px`` its area in detector-input pixels."""

    box: np.ndarray
    confidence: float
    area_px: int


def upsample_prob(prob: np.ndarray, input_size: tuple[int, int]) -> np.ndarray:
    """The detector's map prob (h,w) in [0,1] (at the network's output stride) resized bilinearly to the detector's
    input size (W_in, H_in) -> (H_in, W_in) float32: sub-cell box edges."""
    W, H = input_size
    if prob.shape == (H, W):
        return prob.astype(np.float32, copy=False)
    return cv2.resize(prob.astype(np.float32, copy=False), (W, H), interpolation=cv2.INTER_LINEAR)


def candidates_from_prob(
    prob: np.ndarray,
    input_size: tuple[int, int],
    frame_size: tuple[int, int],
    threshold: float = 0.5,
    join_px: int = 3,
    min_area_px: int = 4,
) -> list[Candidate]:
    """Candidate boxes, most confident first, from the map prob (h,w) of one frame of size (W, H).

    The map is upsampled to the detector input (W_in, H_in) and thresholded; regions closer than ``join_px``
    input pixels are joined (an occluder can cut the visible joint in two), regions under ``min_area_px`` dropped.
    A region's box is the bbox of its above-threshold pixels, its confidence the peak probability inside it.
    """
    p = upsample_prob(prob, input_size)
    on = (p >= threshold).astype(np.uint8)
    if not on.any():
        return []
    joined = cv2.dilate(on, np.ones((2 * join_px + 1,) * 2, np.uint8)) if join_px > 0 else on
    n, labels = cv2.connectedComponents(joined, connectivity=8)
    sx, sy = input_size[0] / frame_size[0], input_size[1] / frame_size[1]
    out = []
    for k in range(1, n):
        ys, xs = np.nonzero((labels == k) & (on > 0))
        if len(xs) < min_area_px:
            continue
        box = np.array([xs.min() / sx, ys.min() / sy, (xs.max() + 1) / sx, (ys.max() + 1) / sy], dtype=np.float64)
        out.append(Candidate(box, float(p[ys, xs].max()), len(xs)))
    return sorted(out, key=lambda c: -c.confidence)


def best_candidate(candidates: list[Candidate]) -> Candidate | None:
    """The most confident candidate (the paper: 'the detection with the highest level of confidence'), or None."""
    return max(candidates, key=lambda c: c.confidence) if candidates else None


def expand_box(box: np.ndarray, margin_px: float, square: bool) -> np.ndarray:
    """A tight box (4,) plus ``margin_px`` each side, squared about its centre when ``square`` — as
    `pico_dist.data.crop.mask_box` does with the mask's box."""
    b = np.asarray(box, dtype=np.float64) + np.array([-margin_px, -margin_px, margin_px, margin_px])
    return square_box(b) if square else b


def full_frame_box(frame_size: tuple[int, int]) -> np.ndarray:
    """The whole frame (W, H) as a box: the fallback crop when nothing is detected."""
    return np.array([0.0, 0.0, float(frame_size[0]), float(frame_size[1])])


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Intersection over union of boxes a (...,4) and b (...,4) (pixel edges) -> (...); 0 for disjoint boxes."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    iw = np.clip(np.minimum(a[..., 2], b[..., 2]) - np.maximum(a[..., 0], b[..., 0]), 0, None)
    ih = np.clip(np.minimum(a[..., 3], b[..., 3]) - np.maximum(a[..., 1], b[..., 1]), 0, None)
    inter = iw * ih
    area = lambda x: (x[..., 2] - x[..., 0]) * (x[..., 3] - x[..., 1])  # noqa: E731
    return inter / np.maximum(area(a) + area(b) - inter, 1e-12)
