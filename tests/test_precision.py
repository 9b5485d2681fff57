"""Mixed precision and memory format on the CPU: bf16 where the CPU has it, channels-last inputs."""

from __future__ import annotations

import json

import pytest
import torch
from helpers import run, smoke_command

from pico_dist.train.loop import model_input, resolve_mixed_precision


def test_auto_is_fp32_on_a_cpu_and_fp16_needs_a_gpu() -> None:
    assert resolve_mixed_precision("auto", cuda=False) == "no"
    assert resolve_mixed_precision("no", cuda=False) == "no"
    with pytest.raises(ValueError, match="fp16 needs a GPU"):
        resolve_mixed_precision("fp16", cuda=False)


def test_bf16_on_a_cpu_follows_its_native_support(monkeypatch) -> None:
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: True)
    assert resolve_mixed_precision("bf16", cuda=False) == "bf16"
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: False)
    with pytest.warns(UserWarning, match="no native bf16"):
        assert resolve_mixed_precision("bf16", cuda=False) == "no"


def test_channels_last_input_has_the_same_values() -> None:
    x = torch.randn(2, 3, 32, 32)
    y = model_input({"image": x}, channels_last=True)
    assert y.is_contiguous(memory_format=torch.channels_last) and not x.is_contiguous(memory_format=torch.channels_last)
    assert torch.equal(x, y) and model_input({"image": x}) is x


@pytest.mark.slow
@pytest.mark.skipif(not torch.cpu._is_avx512_bf16_supported(), reason="this CPU has no native bf16")
def test_a_bf16_channels_last_run_trains_and_evaluates(synth_root, tmp_path) -> None:
    out = tmp_path / "bf16"
    overrides = ("train.precision.mixed_precision=bf16", "train.precision.channels_last=true", "train.epochs=1")
    run(smoke_command(synth_root, out, *overrides), tmp_path)
    s = json.loads((out / "summary.json").read_text())
    assert s["epochs_run"] == 1 and s["evaluation"]["LND"]["ours"]["rot_error_deg"] >= 0
    history = json.loads((out / "history.json").read_text())
    assert all(torch.isfinite(torch.tensor(v)) for k, v in history[0].items() if k.startswith("train/"))
