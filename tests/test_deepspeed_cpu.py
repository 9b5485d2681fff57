"""DeepSpeed ZeRO-2 for real on this CPU, as far as it goes (docs/design/stack.md): one process through Accelerate
(`configs/accelerate/deepspeed_zero2.yaml`, DeepSpeed's CPU accelerator) trains the smoke config, writes the sharded
state to last_state/, and a run stopped after one epoch and resumed from it ends with the same weights as an
uninterrupted one. Two DeepSpeed processes on a CPU fail with one line saying so (multi-rank ZeRO needs GPUs:
scripts/gpu_check.sh)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from helpers import BIN, ROOT, accelerate_with_config, free_port, run, run_failing, smoke_command

from pico_dist.train.checkpoint import load_checkpoint

pytest.importorskip("deepspeed", reason="the deepspeed extra (make setup installs it)")

FAST = ["data.max_frames=8", "data.image_size=64", "eval.at_end=false", "train.max_steps_per_epoch=2"]


def deepspeed_launch(processes: int = 1) -> list[str]:
    """`accelerate launch` with the ZeRO-2 config (run from the repository: it names configs/deepspeed/zero2.json)."""
    return [
        *accelerate_with_config("deepspeed_zero2.yaml"),
        "--num_processes",
        str(processes),
        "--mixed_precision",
        "no",
        "--main_process_port",
        str(free_port()),
    ]


@pytest.mark.slow
def test_zero2_trains_checkpoints_and_resumes_to_identical_weights(synth_root, tmp_path) -> None:
    whole, split = tmp_path / "whole", tmp_path / "split"
    proc = run(smoke_command(synth_root, whole, *FAST, launcher=deepspeed_launch()), ROOT)
    assert "(DistributedType.DEEPSPEED)" in proc.stdout  # DeepSpeed itself, not a CPU stand-in
    assert (whole / "checkpoints" / "last_state").is_dir()
    assert json.loads((whole / "summary.json").read_text())["epochs_run"] == 2
    ckpt = load_checkpoint(whole / "checkpoints" / "last.pt")
    assert ckpt["optimizer"] is None  # the optimiser state is DeepSpeed's, in last_state/
    run(smoke_command(synth_root, split, *FAST, "train.epochs=1", launcher=deepspeed_launch()), ROOT)
    resumed = run(
        smoke_command(synth_root, split, *FAST, "train.output.resume=auto", launcher=deepspeed_launch()), ROOT
    ).stdout
    assert "resumed from" in resumed
    a = load_checkpoint(whole / "checkpoints" / "last.pt")["model"]
    b = load_checkpoint(split / "checkpoints" / "last.pt")["model"]
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key


@pytest.mark.slow
def test_two_deepspeed_processes_on_a_cpu_fail_with_one_line(synth_root, tmp_path) -> None:
    proc = run_failing(smoke_command(synth_root, tmp_path / "x", *FAST, launcher=deepspeed_launch(2)), ROOT)
    assert "DeepSpeed on a CPU runs one process only" in proc.stdout + proc.stderr


def test_the_deepspeed_extra_is_installed_by_make_setup() -> None:
    makefile = (ROOT / "Makefile").read_text()
    assert "deepspeed" in next(line for line in makefile.splitlines() if "pip install --quiet -e" in line)
    assert Path(BIN / "deepspeed").exists() or Path(BIN / "ds_report").exists()
