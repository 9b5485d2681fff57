"""Crops: the training box (mask bbox + margin), and cropping + resizing image, mask and depth with it.

Boxes are (x0, y0, x1, y1) pixel edges (see `pico_dist.geometry.camera`). A box partly outside the
frame is padded with zeros, never shifted, so that the crop K stays exact.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from pico_dist.geometry.camera import crop_affine

#: A box source maps (rgb (H,W,3), mask (H,W) bool) of one frame to a crop box (4,) pixel edges.
BoxSource = Callable[[np.ndarray, np.ndarray], np.ndarray]


class EmptyMaskError(ValueError):
    """The mask has no foreground pixel, so no box can be derived from it."""


def mask_bbox(mask: np.ndarray) -> np.ndarray:
    """Tight box (4,) float64 pixel edges of the foreground of mask (H,W): ``x0 <= x < x1`` holds every pixel."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        raise EmptyMaskError("mask is empty: cannot derive a crop box")
    return np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], dtype=np.float64)


def box_with_margin(tight: np.ndarray, margin_px: float = 30.0, square: bool = False) -> np.ndarray:
    """A tight box (4,) plus ``margin_px`` each side, squared about its centre when ``square`` (float64)."""
    x0, y0, x1, y1 = tight
    box = np.array([x0 - margin_px, y0 - margin_px, x1 + margin_px, y1 + margin_px], dtype=np.float64)
    return square_box(box) if square else box


def mask_box(mask: np.ndarray, margin_px: float = 30.0, square: bool = False) -> np.ndarray:
    """Box of the mask's foreground (H,W) bool plus ``margin_px`` each side; optionally squared about its centre."""
    return box_with_margin(mask_bbox(mask), margin_px, square)


def square_box(box: np.ndarray) -> np.ndarray:
    """Grow the shorter side of box (4,) about its centre so that width == height."""
    x0, y0, x1, y1 = box
    side = max(x1 - x0, y1 - y0)
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    return np.array([cx - side / 2, cy - side / 2, cx + side / 2, cy + side / 2], dtype=np.float64)


def mask_box_source(margin_px: float = 30.0, square: bool = False) -> BoxSource:
    """The training box source: ground-truth mask bbox + margin (the paper's; a detector plugs in later)."""

    def source(rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
        return mask_box(mask, margin_px, square)

    return source


def crop_resize(image: np.ndarray, box: np.ndarray, out_size: tuple[int, int], interpolation: int) -> np.ndarray:
    """Crop ``box`` of image (H,W[,C]) and resize to out_size (W,H); outside the frame is zero-padded."""
    A = crop_affine(box, out_size)[:2]
    return cv2.warpAffine(image, A, out_size, flags=interpolation, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def crop_rgb(rgb: np.ndarray, box: np.ndarray, out_size: tuple[int, int]) -> np.ndarray:
    """RGB crop, bilinear (H',W',3) uint8."""
    return crop_resize(rgb, box, out_size, cv2.INTER_LINEAR)


def crop_mask(mask: np.ndarray, box: np.ndarray, out_size: tuple[int, int]) -> np.ndarray:
    """Mask crop, nearest (H',W') bool."""
    return crop_resize(mask.astype(np.uint8), box, out_size, cv2.INTER_NEAREST) > 0


def crop_depth(depth_mm: np.ndarray, box: np.ndarray, out_size: tuple[int, int]) -> np.ndarray:
    """Depth crop, nearest so that object and background never blend (H',W') float32 mm."""
    return crop_resize(depth_mm.astype(np.float32), box, out_size, cv2.INTER_NEAREST)
