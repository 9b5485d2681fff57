"""PICO: U-Net with a ResNet encoder, segmentation and depth heads, and the pose branch (paper, Methodology).

Outputs (a dict, so DDP and ONNX export handle it):
- ``seg_logits`` (B,1,S,S): segmentation logits at input resolution;
- ``depth`` (B,1,S,S) mm: conv + ReLU, in units of ``length_unit_mm`` (see below);
- ``rot_raw`` (B,9) (tanh, "9d") or (B,6) ("6d"): the raw rotation values; ``R`` (B,3,3) in SO(3)
  (SVD projection with det +1, or Gram-Schmidt for 6d);
- ``xy`` (B,2) in [0,1]: joint origin in the crop (sigmoid);
- ``z`` (B,) mm: ``length_unit_mm · (ELU(·) + 1)`` > 0, so the untrained net starts near 1 unit (100 mm) — the
  paper's linear + ELU, shifted and scaled so that depth is positive and starts at a laparoscopic distance.

``forward_pose`` skips the decoder (the real-time path) and gives the same pose outputs as ``forward``.
"""

from __future__ import annotations

import os

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from pico_dist.geometry.pose_encoding import LENGTH_UNIT_MM
from pico_dist.geometry.rotations import project_to_so3, rotation_6d_to_matrix
from pico_dist.models.encoder import ResNetEncoder


def conv_bn_relu(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class DecoderBlock(nn.Module):
    """Upsample ×2, concatenate the skip (if any), two conv-BN-ReLU."""

    def __init__(self, cin: int, cskip: int, cout: int):
        super().__init__()
        self.convs = nn.Sequential(conv_bn_relu(cin + cskip, cout), conv_bn_relu(cout, cout))

    def forward(self, x: Tensor, skip: Tensor | None) -> Tensor:
        x = F.interpolate(x, scale_factor=2.0, mode="nearest")
        if skip is not None:
            x = torch.cat([x, skip], dim=1)
        return self.convs(x)


class UNetDecoder(nn.Module):
    """U-Net decoder over the five encoder features (strides 2..32) back to stride 1."""

    def __init__(self, encoder_channels: tuple[int, ...], channels: tuple[int, ...] = (256, 128, 64, 32, 16)):
        super().__init__()
        skips = list(encoder_channels[:-1][::-1]) + [0]  # stride 16, 8, 4, 2 skips, then none at stride 1
        cins = [encoder_channels[-1]] + list(channels[:-1])
        self.blocks = nn.ModuleList(DecoderBlock(ci, cs, co) for ci, cs, co in zip(cins, skips, channels, strict=True))
        self.out_channels = channels[-1]

    def forward(self, features: list[Tensor]) -> Tensor:
        x = features[-1]
        skips = features[:-1][::-1] + [None]
        for block, skip in zip(self.blocks, skips, strict=True):
            x = block(x, skip)
        return x


class PoseBranch(nn.Module):
    """Encoder's last features -> downsample (1x1 conv + pool) -> flatten -> shared linear -> R, xy, z heads."""

    def __init__(self, cin: int, rotation: str = "9d", reduced_channels: int = 64, pooled: int = 4, hidden: int = 512):
        super().__init__()
        if rotation not in ("9d", "6d"):
            raise ValueError(f"rotation head must be '9d' (paper) or '6d', got {rotation!r}")
        self.rotation = rotation
        self.down = nn.Sequential(
            nn.Conv2d(cin, reduced_channels, 1, bias=False), nn.BatchNorm2d(reduced_channels), nn.ReLU(inplace=True)
        )
        self.pooled = pooled
        self.shared = nn.Sequential(nn.Linear(reduced_channels * pooled * pooled, hidden), nn.ReLU(inplace=True))
        self.rot_head = nn.Linear(hidden, 9 if rotation == "9d" else 6)
        self.xy_head = nn.Linear(hidden, 2)
        self.z_head = nn.Linear(hidden, 1)

    @torch.no_grad()
    def init_rotation(self, R: Tensor, weight_scale: float = 0.1) -> None:
        """Start the rotation head at rotation R (3,3) for every input: its bias gives R (9d: ``tanh(b) = R / 2``,
        whose SVD projection is R; 6d: R's first two columns) and its weights are scaled by ``weight_scale``, so
        that an untrained network predicts R (e.g. the mean training rotation) instead of a random rotation."""
        R = R.to(self.rot_head.bias.dtype)
        if self.rotation == "9d":
            self.rot_head.bias.copy_(torch.atanh(0.5 * R.reshape(-1)))
        else:
            self.rot_head.bias.copy_(torch.cat([R[:, 0], R[:, 1]]))
        self.rot_head.weight.mul_(weight_scale)

    def forward(self, f: Tensor) -> dict[str, Tensor]:
        h = F.adaptive_avg_pool2d(self.down(f), self.pooled).flatten(1)
        h = self.shared(h)
        if self.rotation == "9d":
            rot_raw = torch.tanh(self.rot_head(h))
            R = project_to_so3(rot_raw.view(-1, 3, 3).float())  # SVD in float32 even under autocast
        else:
            rot_raw = self.rot_head(h)
            R = rotation_6d_to_matrix(rot_raw.float())
        xy = torch.sigmoid(self.xy_head(h))
        z = LENGTH_UNIT_MM * (F.elu(self.z_head(h)).squeeze(-1) + 1.0)
        return {"R": R, "rot_raw": rot_raw, "xy": xy, "z": z}


class PICO(nn.Module):
    """The PICO network. ``forward(x)`` -> all outputs; ``forward_pose(x)`` -> pose outputs only (no decoder)."""

    def __init__(
        self,
        encoder: str = "resnet50",
        encoder_weights: str | os.PathLike | None = None,
        rotation: str = "9d",
        decoder_channels: tuple[int, ...] = (256, 128, 64, 32, 16),
    ):
        super().__init__()
        self.encoder = ResNetEncoder(encoder, encoder_weights)
        self.decoder = UNetDecoder(self.encoder.channels, tuple(decoder_channels))
        c = self.decoder.out_channels
        self.seg_head = nn.Conv2d(c, 1, 3, padding=1)
        self.depth_head = nn.Sequential(nn.Conv2d(c, 1, 3, padding=1), nn.ReLU())
        self.pose = PoseBranch(self.encoder.channels[-1], rotation)

    def _check_input(self, x: Tensor) -> None:
        if x.ndim != 4 or x.shape[1] != 3 or x.shape[-1] % 32 or x.shape[-2] % 32:
            raise ValueError(f"PICO expects images (B,3,H,W) with H and W multiples of 32, got {tuple(x.shape)}")

    def forward(self, x: Tensor, decoder: bool = True) -> dict[str, Tensor]:
        """All outputs; ``decoder=False`` skips the decoder and its heads (pose outputs only).

        Going through ``forward`` (not `forward_pose`) keeps DDP's gradient hooks when only the pose is needed.
        """
        self._check_input(x)
        features = self.encoder(x)
        out = self.pose(features[-1])
        if decoder:
            d = self.decoder(features)
            out["seg_logits"] = self.seg_head(d)
            out["depth"] = LENGTH_UNIT_MM * self.depth_head(d)
        return out

    def forward_pose(self, x: Tensor) -> dict[str, Tensor]:
        """The real-time path: encoder + pose branch; identical pose outputs to ``forward``."""
        return self.forward(x, decoder=False)


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def count_flops(model: PICO, image_size: int = 224, pose_only: bool = False) -> int:
    """FLOPs of one forward pass on a (1,3,S,S) input (torch's FlopCounterMode: 2 per multiply-add)."""
    from torch.utils.flop_counter import FlopCounterMode

    x = torch.zeros(1, 3, image_size, image_size)
    was_training = model.training
    model.eval()
    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        model.forward_pose(x) if pose_only else model(x)
    model.train(was_training)
    return int(counter.get_total_flops())
