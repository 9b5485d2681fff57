"""DeepSpeed ZeRO-2 plumbing: the accelerate config file and its DeepSpeed json are what accelerate reads (ZeRO-2
itself runs in tests/test_deepspeed_cpu.py, one process on this CPU; multi-rank ZeRO on a GPU: scripts/gpu_check.sh)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from accelerate.commands.config.config_args import load_config_from_file
from accelerate.utils import DeepSpeedPlugin, DistributedType

ROOT = Path(__file__).resolve().parents[1]


def test_zero2_accelerate_config_points_at_a_zero2_json() -> None:
    cfg = load_config_from_file(str(ROOT / "configs/accelerate/deepspeed_zero2.yaml"))
    assert cfg.distributed_type == DistributedType.DEEPSPEED
    ds_file = ROOT / cfg.deepspeed_config["deepspeed_config_file"]
    ds = json.loads(ds_file.read_text())
    assert ds["zero_optimization"]["stage"] == 2
    # Batch size, accumulation and clipping come from our config through accelerate ("auto").
    assert ds["train_micro_batch_size_per_gpu"] == ds["gradient_accumulation_steps"] == "auto"
    plugin = DeepSpeedPlugin(hf_ds_config=str(ds_file))
    assert plugin.zero_stage == 2
    assert plugin.deepspeed_config["zero_optimization"]["contiguous_gradients"] is True


@pytest.mark.parametrize(
    ("name", "kind", "processes"),
    [
        ("single_gpu", DistributedType.NO, 1),
        ("multi_gpu", DistributedType.MULTI_GPU, 4),
        ("multi_node", DistributedType.MULTI_GPU, 16),
    ],
)
def test_other_accelerate_configs_parse(name: str, kind, processes: int) -> None:
    cfg = load_config_from_file(str(ROOT / f"configs/accelerate/{name}.yaml"))
    assert cfg.distributed_type == kind and cfg.num_processes == processes
