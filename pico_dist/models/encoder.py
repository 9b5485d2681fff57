"""ResNet encoders from torchvision; weights: none, ImageNet (torchvision's weights API) or a local state dict.

``encoder_weights``: None / "none" (random init); "imagenet": ``torchvision.models.<Net>_Weights.IMAGENET1K_V1``
through torchvision's weights API, which reads the file from the torch hub cache
(``$TORCH_HOME/hub/checkpoints/``, by default ``~/.cache/torch/hub/checkpoints/``) and downloads it there when it is
absent; without a network that is one clear error naming the file to copy there and its URL; or a path to a state
dict (of the ResNet, or of the encoder).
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


class WeightsUnavailable(OSError):
    """ImageNet weights are neither in the torch hub cache nor downloadable; the message says what to copy where."""


def imagenet_weights(name: str) -> torchvision.models.WeightsEnum:
    """torchvision's ImageNet weights entry (``IMAGENET1K_V1``) for encoder ``name``."""
    return getattr(torchvision.models, ENCODERS[name][1]).IMAGENET1K_V1


def imagenet_weights_path(name: str) -> Path:
    """Where torchvision's ImageNet weights for ``name`` lie in the torch hub cache (``$TORCH_HOME`` honoured)."""
    return Path(torch.hub.get_dir()) / "checkpoints" / os.path.basename(imagenet_weights(name).url)


def load_imagenet_state(name: str) -> dict[str, Tensor]:
    """ImageNet state dict of ``name`` via torchvision's weights API: the cached file, else a download into the
    torch hub cache (hash-checked). One-line errors: WeightsUnavailable when the download fails (no network),
    ValueError when the cached file cannot be read."""
    weights, path = imagenet_weights(name), imagenet_weights_path(name)
    try:
        return weights.get_state_dict(progress=True, check_hash=True, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - sorted below into network, download and cached-file problems
        why = f"{type(e).__name__}: {getattr(e, 'reason', None) or e}".splitlines()[0]
        if path.is_file():
            raise ValueError(
                f"{path}: the cached ImageNet weights for {name} cannot be read ({why}); delete the file to download "
                f"it again, or copy {weights.url} there"
            ) from e
        cause = "no network?" if isinstance(e, OSError) else "download failed:"
        raise WeightsUnavailable(
            f"{path}: ImageNet weights for {name} are not in the torch hub cache and cannot be downloaded ({cause} "
            f"{why}); copy {weights.url} to {path}, or pass model.encoder_weights=none|<path to a state dict>"
        ) from e


def load_encoder_state(name: str, encoder_weights: str | os.PathLike | None) -> dict[str, Tensor] | None:
    """The state dict for the encoder, or None for random init."""
    if encoder_weights is None or str(encoder_weights).lower() == "none":
        return None
    if str(encoder_weights) == "imagenet":
        state = load_imagenet_state(name)
    else:
        path = Path(encoder_weights)
        if not path.is_file():
            what = "is a folder, not a state dict file" if path.is_dir() else "encoder_weights file does not exist"
            raise FileNotFoundError(f"{path}: {what} (model.encoder_weights=none|imagenet|<path to a state dict>)")
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as e:  # noqa: BLE001 - a foreign file fails in many ways
            raise ValueError(f"{path}: encoder_weights is not a torch state dict ({type(e).__name__})") from e
        if not isinstance(state, dict):
            raise ValueError(f"{path}: encoder_weights is not a state dict (got {type(state).__name__})")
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
