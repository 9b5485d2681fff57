"""Augmentations that keep the targets consistent with the image.

- Photometric (colour jitter via torchvision, sensor noise, blur): the pose is unchanged. Training applies it to
  batches on the training device (`pico_dist.data.photometric`); `photometric` here is the per-crop reference.
- Crop-box jitter (shift and scale of the box): targets are recomputed from the jittered box, so exact.
- Roll about the optical axis: the image is warped by the homography ``K Rz K⁻¹`` of a pure camera
  rotation, the pose becomes ``Rz [R|t]``, depth values are unchanged (Rz keeps z). Exact for any K. The Dataset
  composes it with the crop's map and warps the crop only.
No flips: a mirrored image is not a rigid motion of the tool.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch
from torchvision.transforms import v2


@dataclass(frozen=True)
class AugmentConfig:
    """The config section ``data.augment`` (training only). All off by default (the paper trains without
    augmentation); the colour-jitter, noise and blur settings apply when ``photometric`` is on."""

    photometric: bool = False
    brightness: float = 0.3
    contrast: float = 0.3
    saturation: float = 0.3
    hue: float = 0.03
    noise_std: float = 0.02  # fraction of the 0..255 range
    blur_probability: float = 0.2
    box_shift: float = 0.0  # max shift as a fraction of the box size
    box_scale: float = 0.0  # max relative change of the box size
    roll_deg: float = 0.0  # max roll about the optical axis, degrees

    @property
    def any(self) -> bool:
        return self.photometric or self.box_shift > 0 or self.box_scale > 0 or self.roll_deg > 0


def roll_about_optical_axis(
    rgb: np.ndarray, mask: np.ndarray, depth_mm: np.ndarray | None, pose: np.ndarray, K: np.ndarray, angle_rad: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
    """Rotate the camera about its z axis: returns the warped rgb, mask, depth and the pose Rz [R|t] (3,4).

    Warps whole frames; the Dataset warps only the crop (`roll_homography` composed with the crop's map)."""
    Rz, H = roll_homography(K, angle_rad)
    size = (rgb.shape[1], rgb.shape[0])
    warp = dict(borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    rgb2 = cv2.warpPerspective(rgb, H, size, flags=cv2.INTER_LINEAR, **warp)
    mask2 = cv2.warpPerspective(mask.astype(np.uint8), H, size, flags=cv2.INTER_NEAREST, **warp) > 0
    depth2 = None if depth_mm is None else cv2.warpPerspective(depth_mm, H, size, flags=cv2.INTER_NEAREST, **warp)
    return rgb2, mask2, depth2, Rz @ pose


def roll_homography(K: np.ndarray, angle_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """Roll about the optical axis: (Rz (3,3) the camera rotation, H = K Rz K⁻¹ (3,3) the map of frame pixels)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return Rz, K @ Rz @ np.linalg.inv(K)


def jitter_box(box: np.ndarray, rng: np.random.Generator, shift: float, scale: float) -> np.ndarray:
    """Shift box (4,) by up to ``shift`` of its size and rescale it by up to ±``scale`` about its centre."""
    x0, y0, x1, y1 = box
    w, h = x1 - x0, y1 - y0
    cx = (x0 + x1) / 2 + rng.uniform(-shift, shift) * w
    cy = (y0 + y1) / 2 + rng.uniform(-shift, shift) * h
    f = 1.0 + rng.uniform(-scale, scale)
    return np.array([cx - f * w / 2, cy - f * h / 2, cx + f * w / 2, cy + f * h / 2])


def photometric(rgb_crop: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator) -> np.ndarray:
    """Colour jitter, optional blur and Gaussian noise on a uint8 crop (H,W,3) -> uint8 (H,W,3)."""
    jitter = v2.ColorJitter(cfg.brightness, cfg.contrast, cfg.saturation, cfg.hue)
    torch_gen_state = torch.random.get_rng_state()
    torch.manual_seed(int(rng.integers(2**31)))  # torchvision draws from torch's RNG: make it follow ours
    out = jitter(torch.from_numpy(rgb_crop).permute(2, 0, 1)).permute(1, 2, 0).numpy()
    torch.random.set_rng_state(torch_gen_state)
    if rng.random() < cfg.blur_probability:
        out = cv2.GaussianBlur(out, (0, 0), rng.uniform(0.5, 1.5))
    if cfg.noise_std > 0:
        noise = rng.normal(0.0, cfg.noise_std * 255.0, out.shape)
        out = np.clip(out.astype(np.float32) + noise, 0, 255).astype(np.uint8)
    return out
