"""The crop detector's network: a small full-frame segmentation net of the joint (no pretrained weights).

``JointSegNet`` takes the whole frame resized to the detector's input size (W_in, H_in) (multiples of 16) and gives
the joint's mask logits at stride 4; `pico_dist.detect.boxes` turns the map into candidate boxes with a confidence.
`DetectorGraph` is what runs at inference and is exported: resized RGB frames as uint8 in (normalised in the graph),
probabilities out. Chosen over a torchvision detector by `benchmarks/detector_choice.py`
(benchmarks/results/detector_choice.json; docs/realtime.md, "The crop detector").
"""

from __future__ import annotations

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from pico_dist.data.imagenet import IMAGENET_MEAN, IMAGENET_STD

#: The network's output stride (input px per map cell).
OUTPUT_STRIDE = 4


def _conv(cin: int, cout: int, stride: int = 1, dilation: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride=stride, padding=dilation, dilation=dilation, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class JointSegNet(nn.Module):
    """Encoder (strides 2, 4, 8, 16; ``width``·(1, 2, 4, 6) channels) and a two-step decoder back to stride 4 with
    skips; ``forward(x)`` (B,3,H,W) ImageNet-normalised, H and W multiples of 16 -> logits (B,1,H/4,W/4)."""

    def __init__(self, width: int = 16):
        super().__init__()
        c1, c2, c3, c4 = width, 2 * width, 4 * width, 6 * width
        self.e1 = _conv(3, c1, stride=2)
        self.e2 = nn.Sequential(_conv(c1, c2, stride=2), _conv(c2, c2))
        self.e3 = nn.Sequential(_conv(c2, c3, stride=2), _conv(c3, c3))
        self.e4 = nn.Sequential(_conv(c3, c4, stride=2), _conv(c4, c4, dilation=2))
        self.d3 = _conv(c4 + c3, c2)
        self.d2 = _conv(c2 + c2, c1)
        self.head = nn.Conv2d(c1, 1, 1)

    def forward(self, x: Tensor) -> Tensor:
        if x.ndim != 4 or x.shape[1] != 3 or x.shape[-1] % 16 or x.shape[-2] % 16:
            raise ValueError(f"JointSegNet expects images (B,3,H,W) with H and W multiples of 16, got {tuple(x.shape)}")
        f2 = self.e2(self.e1(x))
        f3 = self.e3(f2)
        f4 = self.e4(f3)
        d3 = self.d3(torch.cat([F.interpolate(f4, scale_factor=2.0, mode="nearest"), f3], dim=1))
        d2 = self.d2(torch.cat([F.interpolate(d3, scale_factor=2.0, mode="nearest"), f2], dim=1))
        return self.head(d2)


class DetectorGraph(nn.Module):
    """The inference graph (exported to ONNX): frames (B,H_in,W_in,3) uint8 RGB, as `detector_input` gives them ->
    joint probabilities (B,1,H_in/4,W_in/4) in [0,1]. The ImageNet normalisation of `normalise_batch` runs in the
    graph, where onnxruntime does it faster than numpy."""

    scale: Tensor  # buffers (register_buffer)
    shift: Tensor

    def __init__(self, net: JointSegNet):
        super().__init__()
        self.net = net
        self.register_buffer("scale", torch.from_numpy(1.0 / (255.0 * IMAGENET_STD)).view(1, 3, 1, 1))
        self.register_buffer("shift", torch.from_numpy(IMAGENET_MEAN / IMAGENET_STD).view(1, 3, 1, 1))

    def forward(self, frames: Tensor) -> Tensor:
        x = frames.permute(0, 3, 1, 2).float() * self.scale - self.shift
        return torch.sigmoid(self.net(x))


def resize_frame(rgb: np.ndarray, input_size: tuple[int, int]) -> np.ndarray:
    """A frame rgb (H,W,3) uint8 resized to the detector input (W_in, H_in) -> (H_in, W_in, 3) uint8. Bilinear,
    not area interpolation: the real-time path resizes every frame within a 60 FPS frame's 16.7 ms, and area
    interpolation of a full frame costs far more of it; training and inference both resize with this function."""
    return cv2.resize(rgb, input_size, interpolation=cv2.INTER_LINEAR)


def normalise_batch(frames: np.ndarray) -> np.ndarray:
    """uint8 frames (B,H,W,3) RGB -> float32 (B,3,H,W) ImageNet-normalised (the pose network's normalisation)."""
    x = (frames.astype(np.float32) * (1.0 / 255.0) - IMAGENET_MEAN) / IMAGENET_STD
    return np.ascontiguousarray(x.transpose(0, 3, 1, 2))


def detector_input(rgbs: list[np.ndarray], input_size: tuple[int, int]) -> np.ndarray:
    """Frames (each (H,W,3) uint8 RGB, any size) -> the `DetectorGraph`'s input (B,H_in,W_in,3) uint8."""
    return np.stack([resize_frame(f, input_size) for f in rgbs])
