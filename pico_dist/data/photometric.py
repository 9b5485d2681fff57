"""Photometric augmentation of a batch on the training device: colour jitter, blur and sensor noise.

The same operations and parameter distributions as the per-crop reference (`pico_dist.data.augment.photometric`),
each sample drawn independently: torchvision v2's colour-jitter formulas (brightness, contrast and saturation
blends, the HSV hue shift, in a random order per sample), with probability ``blur_probability`` a Gaussian blur
of sigma U(0.5, 1.5) px (reflected borders, as OpenCV's default), then Gaussian noise of ``noise_std`` (fraction
of the range), clipped to [0, 1]. It works on float images in [0, 1], so the reference's rounding to uint8
between steps is gone (at most 1/255 per step). Draws come from an explicit generator seeded by (seed, epoch,
rank): a resumed run gets the same augmentation, and ranks differ.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torchvision.transforms.v2.functional._color import _hsv_to_rgb, _rgb_to_hsv  # torchvision pinned (0.29.1)

from pico_dist.data.config import AugmentConfig
from pico_dist.data.imagenet import IMAGENET_MEAN, IMAGENET_STD

BLUR_SIGMA_PX = (0.5, 1.5)
BLUR_KERNEL_PX = 2 * math.ceil(3 * BLUR_SIGMA_PX[1]) + 1  # 11: OpenCV's kernel for the largest sigma on uint8


def photometric_generator(seed: int, epoch: int, rank: int, device: torch.device | str) -> torch.Generator:
    """The generator of one rank's photometric draws in one epoch (a function of the three, on ``device``)."""
    g = torch.Generator(device=device)
    g.manual_seed((seed * 1_000_003 + epoch) * 1_009 + rank)
    return g


def _uniform(n: int, lo: float, hi: float, g: torch.Generator) -> torch.Tensor:
    return torch.rand(n, generator=g, device=g.device) * (hi - lo) + lo


def _blend(a: torch.Tensor, b: torch.Tensor, ratio: torch.Tensor) -> torch.Tensor:
    """torchvision's blend for float images, per sample: ratio (B,) -> (ratio a + (1 - ratio) b) clipped to [0, 1]."""
    r = ratio.view(-1, 1, 1, 1)
    return (a * r + b * (1.0 - r)).clamp_(0.0, 1.0)


def _grayscale(x: torch.Tensor) -> torch.Tensor:
    r, g, b = x.unbind(dim=-3)
    return r.mul(0.2989).add_(g, alpha=0.587).add_(b, alpha=0.114).unsqueeze(-3)


def adjust_brightness(x: torch.Tensor, f: torch.Tensor) -> torch.Tensor:
    """x (B,3,H,W) in [0,1], f (B,): torchvision's adjust_brightness per sample."""
    return (x * f.view(-1, 1, 1, 1)).clamp_(0.0, 1.0)


def adjust_contrast(x: torch.Tensor, f: torch.Tensor) -> torch.Tensor:
    """torchvision's adjust_contrast per sample: blend with the mean of the grayscale image."""
    return _blend(x, _grayscale(x).mean(dim=(-3, -2, -1), keepdim=True), f)


def adjust_saturation(x: torch.Tensor, f: torch.Tensor) -> torch.Tensor:
    """torchvision's adjust_saturation per sample: blend with the grayscale image."""
    return _blend(x, _grayscale(x), f)


def adjust_hue(x: torch.Tensor, f: torch.Tensor) -> torch.Tensor:
    """torchvision's adjust_hue per sample: f (B,) in [-0.5, 0.5] added to the HSV hue (mod 1)."""
    h, s, v = _rgb_to_hsv(x).unbind(dim=-3)
    h = (h + f.view(-1, 1, 1)).remainder_(1.0)
    return _hsv_to_rgb(torch.stack((h, s, v), dim=-3))


def color_jitter(x: torch.Tensor, cfg: AugmentConfig, g: torch.Generator) -> torch.Tensor:
    """torchvision v2 ColorJitter with independent factors and order per sample: x (B,3,H,W) in [0,1]."""
    B = x.shape[0]
    ops = []
    for op, amount, centre in (
        (adjust_brightness, cfg.brightness, 1.0),
        (adjust_contrast, cfg.contrast, 1.0),
        (adjust_saturation, cfg.saturation, 1.0),
        (adjust_hue, cfg.hue, 0.0),
    ):
        lo = -amount if centre == 0.0 else max(0.0, 1.0 - amount)
        ops.append((op, _uniform(B, lo, centre + amount, g), amount > 0))
    order = torch.rand(B, len(ops), generator=g, device=g.device).argsort(dim=1)  # a uniform permutation each
    x = x.clone()
    for step in range(len(ops)):
        for j, (op, factor, active) in enumerate(ops):
            idx = (order[:, step] == j).nonzero().flatten()
            if active and len(idx):
                x[idx] = op(x[idx], factor[idx])
    return x


def gaussian_blur(x: torch.Tensor, sigma: torch.Tensor, kernel_px: int = BLUR_KERNEL_PX) -> torch.Tensor:
    """Separable Gaussian blur, sigma (B,) px per sample, reflected borders: x (B,C,H,W) -> (B,C,H,W)."""
    B, C, H, W = x.shape
    r = kernel_px // 2
    d = torch.arange(-r, r + 1, device=x.device, dtype=x.dtype)
    k = torch.exp(-(d[None] ** 2) / (2 * sigma.to(x.dtype)[:, None] ** 2))
    k = (k / k.sum(dim=1, keepdim=True)).repeat_interleave(C, dim=0)  # (B*C, k)
    y = F.pad(x.reshape(1, B * C, H, W), (r, r, r, r), mode="reflect")
    y = F.conv2d(y, k[:, None, None, :], groups=B * C)
    y = F.conv2d(y, k[:, None, :, None], groups=B * C)
    return y.reshape(B, C, H, W)


def _imagenet(device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    mean = torch.tensor(IMAGENET_MEAN, device=device, dtype=torch.float32).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD, device=device, dtype=torch.float32).view(1, 3, 1, 1)
    return mean, std


def photometric(x: torch.Tensor, cfg: AugmentConfig, g: torch.Generator) -> torch.Tensor:
    """Colour jitter, blur and noise of images x (B,3,H,W) float32 in [0,1] -> the same, each sample its own draws."""
    x = color_jitter(x, cfg, g)
    B = x.shape[0]
    blurred = (torch.rand(B, generator=g, device=g.device) < cfg.blur_probability).nonzero().flatten()
    sigma = _uniform(B, *BLUR_SIGMA_PX, g)
    if len(blurred):
        x[blurred] = gaussian_blur(x[blurred], sigma[blurred])
    if cfg.noise_std > 0:
        x = (x + torch.randn(x.shape, generator=g, device=g.device) * cfg.noise_std).clamp_(0.0, 1.0)
    return x


def photometric_batch(images: torch.Tensor, cfg: AugmentConfig, g: torch.Generator) -> torch.Tensor:
    """Photometric augmentation of ImageNet-normalised images (B,3,H,W) on their device -> the same layout."""
    mean, std = _imagenet(images.device)
    x = photometric((images.float() * std + mean).clamp_(0.0, 1.0), cfg, g)
    return ((x - mean) / std).to(images.dtype)


def prepare_images(
    images: torch.Tensor, cfg: AugmentConfig | None = None, g: torch.Generator | None = None
) -> torch.Tensor:
    """A training batch's images on the device, ready for the network: uint8 (B,3,H,W) RGB (what the training
    Dataset hands over: 4x fewer bytes through the loader's shared memory and to the GPU) -> float32 ImageNet-
    normalised, with the photometric augmentation when ``cfg.photometric``. The normalisation is ``(v / 255 - mean)
    / std`` in float32, the Dataset's own (`normalise_image`), bit for bit. Float input is taken as normalised
    already (only augmented)."""
    augment: tuple[AugmentConfig, torch.Generator] | None = None
    if cfg is not None and cfg.photometric:
        if g is None:
            raise ValueError("prepare_images: the photometric augmentation needs a generator g (photometric_generator)")
        augment = (cfg, g)
    if images.is_floating_point():
        return photometric_batch(images, *augment) if augment is not None else images
    mean, std = _imagenet(images.device)
    x = images.float() / 255.0
    if augment is not None:
        x = photometric(x, *augment)
    return (x - mean) / std
