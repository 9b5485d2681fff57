"""The detector's training data: whole frames at the detector's input size and their joint masks.

A split's frames are read once into memory at the input size (W_in, H_in) (a SurgRIPE frame, 960x540, is 0.4 MB
at 256x144), with the ground-truth box of each frame (`tight_mask_box`, full-frame pixel edges). Training draws
random flips, scale/shift and brightness/contrast from them (`augment_batch`); the target is the mask's coverage of
each cell of the network's output (`target_map`), so the detector learns the same region whose box the pose
network's crops are built from (the TRAIN masks' boxes).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from tqdm.auto import tqdm

from pico_dist.data.surgripe import DataError, SurgRIPESplit
from pico_dist.detect.model import resize_frame


@dataclass(frozen=True)
class FrameSet:
    """``images`` (N,H_in,W_in,3) uint8 RGB, ``masks`` (N,H_in,W_in) float32 coverage in [0,1], ``boxes`` (N,4)
    tight ground-truth boxes of the full frames (pixel edges), ``frame_sizes`` (N,2) (W, H), ``names``."""

    images: np.ndarray
    masks: np.ndarray
    boxes: np.ndarray
    frame_sizes: np.ndarray
    names: list[str]

    def __len__(self) -> int:
        return len(self.names)


def tight_mask_box(mask: np.ndarray) -> np.ndarray:
    """The mask's (H,W) bool bounding box (4,) pixel edges (x0, y0, x1 + 1, y1 + 1), no margin."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        raise ValueError("mask is empty")
    return np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], dtype=np.float64)


def load_frames(
    split: SurgRIPESplit, input_size: tuple[int, int], indices: list[int] | None = None, progress: bool = True
) -> FrameSet:
    """Frames ``indices`` of ``split`` resized to ``input_size`` (W_in, H_in) as the detector sees them, their mask
    coverage (area interpolation) and ground-truth boxes."""
    indices = list(range(len(split))) if indices is None else indices
    images, masks, boxes, sizes, names = [], [], [], [], []
    for i in tqdm(indices, desc=f"read {split.tool}/{split.split}", disable=not progress, leave=False):
        s = split[i]
        if not s.mask.any():
            raise DataError(f"{split.frames[i].mask}: mask is empty")
        images.append(resize_frame(s.rgb, input_size))  # as at inference
        masks.append(cv2.resize(s.mask.astype(np.float32), input_size, interpolation=cv2.INTER_AREA))
        boxes.append(tight_mask_box(s.mask))
        sizes.append((s.mask.shape[1], s.mask.shape[0]))
        names.append(s.name)
    return FrameSet(np.stack(images), np.stack(masks), np.stack(boxes), np.array(sizes), names)


def random_affine(rng: np.random.Generator, size: tuple[int, int], scale: float, shift: float) -> np.ndarray:
    """A (2,3) map of the input image (W_in, H_in): a random horizontal flip, a zoom by up to ±``scale`` about the
    centre and a shift by up to ``shift`` of the size."""
    W, H = size
    s = np.exp(rng.uniform(-np.log1p(scale), np.log1p(scale)))
    flip = -1.0 if rng.random() < 0.5 else 1.0
    cx, cy = W / 2 + rng.uniform(-shift, shift) * W, H / 2 + rng.uniform(-shift, shift) * H
    return np.array([[flip * s, 0.0, cx - flip * s * W / 2], [0.0, s, cy - s * H / 2]])


def augment_frame(
    image: np.ndarray, mask: np.ndarray, rng: np.random.Generator, scale: float = 0.25, shift: float = 0.15
) -> tuple[np.ndarray, np.ndarray]:
    """One training view of (image (H,W,3) uint8, mask (H,W) float32): the same random affine on both (zero
    outside), then brightness/contrast on the image."""
    H, W = mask.shape
    A = random_affine(rng, (W, H), scale, shift)
    border = cv2.BORDER_CONSTANT  # zero outside: no mirrored tool without its mask
    img = cv2.warpAffine(image, A, (W, H), flags=cv2.INTER_LINEAR, borderMode=border, borderValue=0)
    m = cv2.warpAffine(mask, A, (W, H), flags=cv2.INTER_LINEAR, borderMode=border, borderValue=0)
    gain, bias = rng.uniform(0.7, 1.3), rng.uniform(-25, 25)
    img = np.clip(img.astype(np.float32) * gain + bias, 0, 255).astype(np.uint8)
    return img, m


def target_map(masks: np.ndarray, stride: int) -> np.ndarray:
    """Mask coverage (B,H_in,W_in) -> the detector's target (B,1,H_in/stride,W_in/stride): the mean coverage of
    each output cell."""
    B, H, W = masks.shape
    return masks.reshape(B, H // stride, stride, W // stride, stride).mean(axis=(2, 4))[:, None].astype(np.float32)
