"""Augmentations that keep the targets consistent with the image.

- Photometric (colour jitter via torchvision, sensor noise, blur): the pose is unchanged. Training applies it to
  batches on the training device (`pico_dist.data.photometric`); `photometric` here is the per-crop reference.
- Crop-box jitter (shift and scale of the box): targets are recomputed from the jittered box, so exact.
- Roll about the optical axis: the image is warped by the homography ``K Rz K⁻¹`` of a pure camera
  rotation, the pose becomes ``Rz [R|t]``, depth values are unchanged (Rz keeps z). Exact for any K. The Dataset
  composes it with the crop's map and warps the crop only.
- Synthetic occluders over the crop (another instrument's shaft, or a tissue/blood blob) hiding a drawn fraction of
  the joint's pixels: the pose is unchanged; the mask and depth targets lose the hidden pixels, as TEST_OCC's
  masks hold only the visible joint (`occlude`).
No flips: a mirrored image is not a rigid motion of the tool.
"""

from __future__ import annotations

import cv2
import numpy as np
import torch
from torchvision.transforms import v2

from pico_dist.data.config import AugmentConfig


def roll_about_optical_axis(
    rgb: np.ndarray, mask: np.ndarray, depth_mm: np.ndarray | None, pose: np.ndarray, K: np.ndarray, angle_rad: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
    """Rotate the camera about its z axis: returns the warped rgb, mask, depth and the pose Rz [R|t] (3,4).

    Warps whole frames; the Dataset warps only the crop (`roll_homography` composed with the crop's map)."""
    Rz, H = roll_homography(K, angle_rad)
    size = (rgb.shape[1], rgb.shape[0])

    def warp(a: np.ndarray, flags: int) -> np.ndarray:
        return cv2.warpPerspective(a, H, size, flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=0)

    rgb2 = warp(rgb, cv2.INTER_LINEAR)
    mask2 = warp(mask.astype(np.uint8), cv2.INTER_NEAREST) > 0
    depth2 = None if depth_mm is None else warp(depth_mm, cv2.INTER_NEAREST)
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


def occluder_mask(joint_c: np.ndarray, rng: np.random.Generator, cover: float) -> tuple[np.ndarray, bool]:
    """A synthetic occluder (S,S) bool over a crop whose joint pixels are ``joint_c`` (S,S) bool, and whether it is a
    shaft: a straight band (another instrument's shaft, crossing the crop) or a blob (a tissue flap, blood), placed
    and sized so that it hides about ``cover`` (0..1) of the joint's pixels (the nearest reachable fraction)."""
    S = joint_c.shape[0]
    ys, xs = (a.astype(np.float32) for a in np.nonzero(joint_c))
    if rng.random() < 0.5:  # a band at a random angle, 1-1.6x as wide as the share of the joint's extent across it
        theta = rng.uniform(0.0, np.pi)
        n = np.array([np.cos(theta), np.sin(theta)], dtype=np.float32)
        d_joint = xs * n[0] + ys * n[1]
        extent = float(d_joint.max() - d_joint.min()) + 1.0
        width = max(3.0, rng.uniform(1.0, 1.6) * cover * extent)
        # the band |d - c| < width/2 over the joint: choose the centre c with the wanted share of joint pixels
        centres = np.quantile(d_joint, np.linspace(0.0, 1.0, 41))
        shares = np.array([(np.abs(d_joint - c) < width / 2).mean() for c in centres])
        c = centres[int(np.argmin(np.abs(shares - cover)))]
        axis = np.arange(S, dtype=np.float32)
        return np.abs(axis[None, :] * n[0] + axis[:, None] * n[1] - c) < width / 2, True
    k = int(rng.integers(len(xs)))  # a lumpy disc about one joint pixel, its radius the share's quantile
    cx, cy = float(xs[k]), float(ys[k])
    phase, amp = rng.uniform(0, 2 * np.pi, 3), rng.uniform(0.0, 0.25, 3)

    def lumpy_distance(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        angle = np.arctan2(y - cy, x - cx)
        lumps = 1.0 + sum(a * np.sin((i + 2) * angle + p) for i, (a, p) in enumerate(zip(amp, phase, strict=True)))
        return np.hypot(x - cx, y - cy) / lumps

    r = float(np.quantile(lumpy_distance(xs, ys), cover))
    reach = r * (1.0 + float(amp.sum()))  # the blob lies within this radius (lumps <= 1 + the amplitudes)
    x0, y0 = max(0, int(np.floor(cx - reach))), max(0, int(np.floor(cy - reach)))
    x1, y1 = min(S, int(np.ceil(cx + reach)) + 1), min(S, int(np.ceil(cy + reach)) + 1)
    wy, wx = np.mgrid[y0:y1, x0:x1].astype(np.float32)  # only the window the blob can reach
    occ = np.zeros((S, S), dtype=bool)
    occ[y0:y1, x0:x1] = lumpy_distance(wx, wy) <= r
    return occ, False


def occluder_colours(ys: np.ndarray, xs: np.ndarray, size: int, rng: np.random.Generator, metallic: bool) -> np.ndarray:
    """An occluder's colours (N,3) uint8 at its pixels (``ys``, ``xs``) of a crop ``size`` px wide: brushed grey
    metal shaded across the crop, or dark-red tissue/blood."""
    if metallic:
        base, slope = rng.uniform(70, 200), rng.uniform(20, 60)
        along = xs if rng.random() < 0.5 else ys
        shade = base + slope * (2.0 * along / (size - 1) - 1.0)
        rgb = shade[:, None] + rng.normal(0, 6, (len(ys), 3))
    else:
        colour = np.array([rng.uniform(110, 200), rng.uniform(20, 70), rng.uniform(20, 60)])
        rgb = colour[None, :] * rng.uniform(0.7, 1.1) + rng.normal(0, 10, (len(ys), 3))
    return np.clip(rgb, 0, 255).astype(np.uint8)


def occlude(
    rgb_c: np.ndarray, mask_c: np.ndarray, depth_c: np.ndarray, rng: np.random.Generator, cfg: AugmentConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """With ``cfg.occlusion_probability``, paint a synthetic occluder over the crop: rgb (S,S,3) uint8, mask (S,S)
    bool and depth (S,S) float32 mm come back with the hidden joint pixels removed from mask and depth (0 = none).
    The pose is unchanged. A crop without joint pixels, or one the draw skips, is returned as it is."""
    if cfg.occlusion_probability <= 0 or rng.random() >= cfg.occlusion_probability or not mask_c.any():
        return rgb_c, mask_c, depth_c
    cover = rng.uniform(cfg.occlusion_min, cfg.occlusion_max)
    occ, shaft = occluder_mask(mask_c, rng, cover)
    if occ[mask_c].all():  # never the whole joint: the targets would be empty
        return rgb_c, mask_c, depth_c
    ys, xs = np.nonzero(occ)
    rgb = rgb_c.copy()
    rgb[ys, xs] = occluder_colours(ys, xs, occ.shape[1], rng, metallic=shaft)
    depth = depth_c.copy()
    depth[occ] = 0.0
    return rgb, mask_c & ~occ, depth
