"""ResNet encoders from torchvision, with weights from nowhere but local disk.

``encoder_weights``: None (random init), "imagenet" (torchvision's file in the local torch hub cache; a clear
error when absent — nothing is ever downloaded), or a path to a state dict (of the ResNet, or of the encoder).
"""

from __future__ import annotations

import os
from pathlib import Path

import torch
import torchvision
from torch import Tensor, nn

ENCODERS: dict[str, tuple[str, str]] = {
    # name: (torchvision builder, weights enum attribute)
    "resnet18": ("resnet18", "ResNet18_Weights"),
    "resnet34": ("resnet34", "ResNet34_Weights"),
    "resnet50": ("resnet50", "ResNet50_Weights"),
}


def imagenet_weights_path(name: str) -> Path:
    """Where torchvision's ImageNet weights for ``name`` lie in the local torch hub cache."""
    weights = getattr(torchvision.models, ENCODERS[name][1]).IMAGENET1K_V1
    return Path(torch.hub.get_dir()) / "checkpoints" / os.path.basename(weights.url)


def load_encoder_state(name: str, encoder_weights: str | os.PathLike | None) -> dict[str, Tensor] | None:
    """The state dict for the encoder, or None for random init."""
    if encoder_weights is None or str(encoder_weights).lower() == "none":
        return None
    if str(encoder_weights) == "imagenet":
        path = imagenet_weights_path(name)
        if not path.is_file():
            raise FileNotFoundError(
                f"ImageNet weights for {name} are not in the local torch hub cache ({path}); nothing is downloaded "
                f"at run time: copy the file there, pass encoder_weights=<path to a state dict>, or use none"
            )
    else:
        path = Path(encoder_weights)
        if not path.is_file():
            raise FileNotFoundError(f"encoder_weights file {path} does not exist")
    state = torch.load(path, map_location="cpu", weights_only=True)
    state = {k.removeprefix("encoder."): v for k, v in state.items()}
    # Our encoder names the stem "stem.0" / "stem.1"; torchvision's ResNet calls them conv1 / bn1.
    return {k.replace("stem.0.", "conv1.", 1).replace("stem.1.", "bn1.", 1): v for k, v in state.items()}


class ResNetEncoder(nn.Module):
    """ResNet trunk returning the five feature maps at strides 2, 4, 8, 16, 32."""

    def __init__(self, name: str = "resnet50", encoder_weights: str | os.PathLike | None = None):
        super().__init__()
        if name not in ENCODERS:
            raise ValueError(f"unknown encoder {name!r}; choose one of {sorted(ENCODERS)}")
        net = getattr(torchvision.models, ENCODERS[name][0])(weights=None)
        state = load_encoder_state(name, encoder_weights)
        if state is not None:
            missing, unexpected = net.load_state_dict(state, strict=False)
            missing = [k for k in missing if not k.startswith("fc.")]
            if missing:
                raise ValueError(f"encoder_weights {encoder_weights}: missing keys for {name}: {missing[:5]} ...")
        self.stem = nn.Sequential(net.conv1, net.bn1, net.relu)
        self.pool = net.maxpool
        self.layer1, self.layer2, self.layer3, self.layer4 = net.layer1, net.layer2, net.layer3, net.layer4
        expansion = 4 if name == "resnet50" else 1
        self.channels: tuple[int, ...] = (64, 64 * expansion, 128 * expansion, 256 * expansion, 512 * expansion)

    def forward(self, x: Tensor) -> list[Tensor]:
        f1 = self.stem(x)
        f2 = self.layer1(self.pool(f1))
        f3 = self.layer2(f2)
        f4 = self.layer3(f3)
        f5 = self.layer4(f4)
        return [f1, f2, f3, f4, f5]
