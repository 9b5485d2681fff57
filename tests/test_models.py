"""PICO network: shapes and ranges, the decoder-free path, encoder weights, parameter/FLOP counts."""

from __future__ import annotations

import re
import urllib.error

import pytest
import torch
import torchvision
from helpers import random_rotations

from pico_dist.geometry import geodesic_angle, is_rotation
from pico_dist.models import PICO, count_flops, count_parameters
from pico_dist.models.encoder import WeightsUnavailable, imagenet_weights_path


@pytest.mark.parametrize("encoder", ["resnet18", "resnet34", "resnet50"])
@pytest.mark.parametrize("rotation", ["9d", "6d"])
def test_shapes_and_ranges(encoder: str, rotation: str) -> None:
    torch.manual_seed(0)
    model = PICO(encoder, rotation=rotation).train()
    out = model(torch.randn(3, 3, 64, 96) * 3)
    assert out["seg_logits"].shape == (3, 1, 64, 96) and out["depth"].shape == (3, 1, 64, 96)
    assert out["R"].shape == (3, 3, 3) and out["xy"].shape == (3, 2) and out["z"].shape == (3,)
    assert out["rot_raw"].shape == (3, 9 if rotation == "9d" else 6)
    assert bool(is_rotation(out["R"], atol=1e-5).all())
    assert (out["xy"] >= 0).all() and (out["xy"] <= 1).all()
    assert (out["z"] > 0).all() and (out["depth"] >= 0).all()
    if rotation == "9d":
        assert out["rot_raw"].abs().max() <= 1.0  # tanh


@pytest.mark.parametrize("encoder", ["resnet18", "resnet50"])
def test_forward_pose_equals_full_forward_bit_for_bit(encoder: str) -> None:
    torch.manual_seed(1)
    model = PICO(encoder).eval()
    x = torch.randn(2, 3, 64, 64)
    with torch.no_grad():
        full, pose = model(x), model.forward_pose(x)
    assert set(pose) == {"R", "rot_raw", "xy", "z"}
    for k in pose:
        assert torch.equal(full[k], pose[k]), k


def test_bad_input_shape_is_an_error() -> None:
    with pytest.raises(ValueError, match="multiples of 32"):
        PICO("resnet18")(torch.randn(1, 3, 50, 64))
    with pytest.raises(ValueError, match="unknown encoder"):
        PICO("vgg16")
    with pytest.raises(ValueError, match="rotation head"):
        PICO("resnet18", rotation="quat")


def test_encoder_weights_from_a_state_dict(tmp_path) -> None:
    torch.manual_seed(2)
    src = PICO("resnet18")
    path = tmp_path / "enc.pt"
    torch.save({f"encoder.{k}": v for k, v in src.encoder.state_dict().items()}, path)
    dst = PICO("resnet18", encoder_weights=path)
    for (k, a), b in zip(src.encoder.state_dict().items(), dst.encoder.state_dict().values(), strict=True):
        assert torch.equal(a, b), k


def _offline(monkeypatch, tmp_path) -> list[str]:
    """An empty torch hub cache and a downloader that fails as it does without a network; returns the URLs tried."""
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    tried: list[str] = []

    def no_network(url: str, *args, **kwargs) -> None:
        tried.append(url)
        raise urllib.error.URLError("[Errno -3] Temporary failure in name resolution")

    monkeypatch.setattr(torch.hub, "download_url_to_file", no_network)
    return tried


def test_imagenet_weights_offline_is_one_clear_line(tmp_path, monkeypatch) -> None:
    tried = _offline(monkeypatch, tmp_path)
    path = imagenet_weights_path("resnet50")
    assert not path.exists() and str(path).startswith(str(tmp_path))
    with pytest.raises(WeightsUnavailable) as info:
        PICO("resnet50", encoder_weights="imagenet")
    url = torchvision.models.ResNet50_Weights.IMAGENET1K_V1.url
    assert tried == [url]  # torchvision's weights API tried to download into the hub cache
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"{path}: ")
    assert "no network" in message and f"copy {url} to {path}" in message
    assert not path.exists()


def test_imagenet_weights_in_the_cache_are_used_without_download(tmp_path, monkeypatch) -> None:
    tried = _offline(monkeypatch, tmp_path)
    torch.manual_seed(3)
    state = torchvision.models.resnet18(weights=None).state_dict()
    path = imagenet_weights_path("resnet18")
    path.parent.mkdir(parents=True)
    torch.save(state, path)
    enc = PICO("resnet18", encoder_weights="imagenet").encoder
    assert tried == []
    assert torch.equal(enc.stem[0].weight, state["conv1.weight"])
    assert torch.equal(enc.layer4[1].bn2.running_var, state["layer4.1.bn2.running_var"])


def test_bad_encoder_weights_files_name_the_file(tmp_path) -> None:
    with pytest.raises(FileNotFoundError, match=re.escape(f"{tmp_path / 'nope.pt'}: encoder_weights file does not")):
        PICO("resnet18", encoder_weights=tmp_path / "nope.pt")
    text = tmp_path / "weights.txt"
    text.write_text("not weights")
    with pytest.raises(ValueError, match=re.escape(f"{text}: encoder_weights is not a torch state dict")):
        PICO("resnet18", encoder_weights=text)


def test_decoder_free_path_is_cheaper() -> None:
    model = PICO("resnet18")
    full, pose = count_flops(model, 224), count_flops(model, 224, pose_only=True)
    assert 0 < pose < full
    n_pose = count_parameters(model.encoder) + count_parameters(model.pose)
    assert n_pose < count_parameters(model)


@pytest.mark.parametrize("rotation", ["9d", "6d"])
def test_init_rotation_makes_the_untrained_network_predict_that_rotation(rotation: str) -> None:
    torch.manual_seed(0)
    R = torch.from_numpy(random_rotations(5, 1)[0]).float()
    model = PICO("resnet18", rotation=rotation)
    model.pose.init_rotation(R)
    out = model.eval().forward_pose(torch.randn(4, 3, 64, 64))
    err = torch.rad2deg(geodesic_angle(out["R"], R.expand(4, 3, 3)))
    assert err.max().item() < 5.0
    # without it, an untrained network's rotation is far from R
    far = PICO("resnet18", rotation=rotation).eval().forward_pose(torch.randn(4, 3, 64, 64))["R"]
    assert torch.rad2deg(geodesic_angle(far, R.expand(4, 3, 3))).min().item() > 5.0
