"""PICO network: shapes and ranges, the decoder-free path, encoder weights, parameter/FLOP counts."""

from __future__ import annotations

import pytest
import torch

from pico_dist.geometry import is_rotation
from pico_dist.models import PICO, count_flops, count_parameters
from pico_dist.models.encoder import imagenet_weights_path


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


def test_imagenet_weights_absent_is_a_clear_error(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    assert not imagenet_weights_path("resnet50").exists()
    with pytest.raises(FileNotFoundError, match="not in the local torch hub cache.*nothing is downloaded"):
        PICO("resnet50", encoder_weights="imagenet")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        PICO("resnet18", encoder_weights=tmp_path / "nope.pt")


def test_decoder_free_path_is_cheaper() -> None:
    model = PICO("resnet18")
    full, pose = count_flops(model, 224), count_flops(model, 224, pose_only=True)
    assert 0 < pose < full
    n_pose = count_parameters(model.encoder) + count_parameters(model.pose)
    assert n_pose < count_parameters(model)
