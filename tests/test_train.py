"""Training under Accelerate on the CPU: real 2-rank runs, DDP equivalence, resume after SIGKILL,
early stopping, checkpoints and the end-of-training evaluation."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import IMPORT_TIMES, ROOT, accelerate_launch, imported_modules, run, smoke_command
from torch.utils.data import DataLoader

from pico_dist.data.config import DataConfig
from pico_dist.data.dataset import PICODataset
from pico_dist.data.surgripe import SurgRIPESplit
from pico_dist.models import PICO
from pico_dist.train.checkpoint import load_checkpoint


def summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


@pytest.mark.slow
def test_single_process_run_writes_checkpoints_and_evaluation(synth_root, tmp_path) -> None:
    out = tmp_path / "run"
    proc = run(smoke_command(synth_root, out, "eval.splits=[TEST,TEST_OCC]"), tmp_path, env=IMPORT_TIMES)
    s = summary(out)
    assert s["world_size"] == 1 and s["epochs_run"] == 2
    modules = imported_modules(proc.stderr)
    assert "accelerate" in modules and not {m for m in modules if m.split(".")[0] == "deepspeed"}  # not a DeepSpeed run
    for name in ("last", "best"):
        ckpt = load_checkpoint(out / "checkpoints" / f"{name}.pt")  # weights_only=True
        assert {"model", "optimizer", "scheduler", "epoch", "rng", "config", "metric", "early_stopping"} <= set(ckpt)
    best_is_last = load_checkpoint(out / "checkpoints" / "best.pt")["epoch"] == s["epochs_run"] - 1
    assert best_is_last == os.path.samefile(out / "checkpoints" / "best.pt", out / "checkpoints" / "last.pt")
    assert (out / "config.yaml").is_file() and (out / "training_curves.png").stat().st_size > 0
    ev = out / "eval"
    for split in ("TEST", "TEST_OCC"):
        poses = sorted((ev / "predictions" / "LND" / split / "pose").glob("*.npy"))
        assert len(poses) == 4 and np.load(poses[0]).shape == (3, 4)
        assert (ev / f"results_LND_{split}.md").is_file() and (ev / f"results_LND_{split}.csv").is_file()
    assert (ev / "error_decomposition.png").stat().st_size > 0
    md = (ev / "results.md").read_text()
    assert "published (PICO paper, Table 1)" in md and "baseline: mean training pose" in md
    assert "| this run | pico_dist (this run) |" in md and "### Against the baseline" in md
    assert set(s["evaluation"]) == {"LND", "LND_OCC"}
    # The same evaluation from the command line, into another folder.
    from pico_dist.cli import main

    assert (
        main(
            [
                "evaluate",
                "--checkpoint",
                str(out / "checkpoints" / "best.pt"),
                "--data",
                str(synth_root),
                "--tool",
                "LND",
                "--splits",
                "TEST",
                "--out",
                str(tmp_path / "cli_eval"),
            ]
        )
        == 0
    )
    assert len(list((tmp_path / "cli_eval" / "predictions" / "LND" / "TEST" / "pose").glob("*.npy"))) == 4


@pytest.mark.slow
def test_two_real_ranks_on_cpu(synth_root, tmp_path) -> None:
    """`accelerate launch --multi_gpu --num_processes 2` on a CPU machine runs 2 gloo ranks (Accelerator(cpu=True))."""
    out = tmp_path / "ddp"
    launcher = accelerate_launch(2)
    proc = run(smoke_command(synth_root, out, "eval.at_end=false", launcher=launcher), tmp_path)
    s = summary(out)
    assert s["world_size"] == 2, s
    assert "world size 2 (DistributedType.MULTI_CPU)" in proc.stdout
    assert s["epochs_run"] == 2 and (out / "checkpoints" / "best.pt").is_file()


@pytest.mark.slow
def test_two_ranks_of_4_equal_one_rank_of_8(synth_root, tmp_path) -> None:
    split = SurgRIPESplit(synth_root, "LND", "TRAIN")
    ds = PICODataset(split, indices=list(range(8)), config=DataConfig(image_size=64), cache_dir=tmp_path / "c")
    batch_path = tmp_path / "batch.pt"
    torch.save(next(iter(DataLoader(ds, batch_size=8))), batch_path)
    script = str(ROOT / "tests" / "ddp_one_step.py")
    run([*accelerate_launch(1), script, str(batch_path), str(tmp_path / "one.pt")], tmp_path)
    run([*accelerate_launch(2), script, str(batch_path), str(tmp_path / "two.pt")], tmp_path)
    one, two = torch.load(tmp_path / "one.pt"), torch.load(tmp_path / "two.pt")
    assert (one.pop("world_size"), two.pop("world_size")) == (1, 2)
    torch.manual_seed(0)
    init = PICO("resnet18").state_dict()
    moved = max((one[k].float() - init[k].float()).abs().max().item() for k in one)
    assert moved > 1e-3  # the step did change the weights
    for k in one:
        assert torch.allclose(one[k].float(), two[k].float(), atol=1e-5, rtol=1e-4), k


@pytest.mark.slow
def test_resume_after_sigkill_matches_an_uninterrupted_run(synth_root, tmp_path) -> None:
    args = ("train.epochs=4", "eval.at_end=false")
    straight = tmp_path / "straight"
    run(smoke_command(synth_root, straight, *args), tmp_path)

    killed = tmp_path / "killed"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        smoke_command(synth_root, killed, *args),
        cwd=tmp_path,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    last = killed / "checkpoints" / "last.pt"
    deadline = time.time() + 300
    while not last.is_file() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)  # mid-training: epoch 0 is saved, epoch 1 is running
    proc.wait()
    assert proc.returncode == -signal.SIGKILL and not (killed / "summary.json").exists()
    assert load_checkpoint(last)["epoch"] < 3

    resumed = run(smoke_command(synth_root, killed, *args, "train.output.resume=auto"), tmp_path)
    assert "resumed from" in resumed.stdout
    a = load_checkpoint(straight / "checkpoints" / "last.pt")
    b = load_checkpoint(last)
    assert a["epoch"] == b["epoch"] == 3
    for k in a["model"]:
        assert torch.allclose(a["model"][k].float(), b["model"][k].float(), atol=1e-5), k
    assert [h["epoch"] for h in b["history"]] == [0, 1, 2, 3]


@pytest.mark.slow
def test_early_stopping_stops_after_exactly_patience_stale_epochs(synth_root, tmp_path) -> None:
    out = tmp_path / "es"
    # min_delta so large that only the first epoch counts as an improvement.
    stopping = ("train.early_stopping.patience=2", "train.early_stopping.min_delta=1e9")
    run(smoke_command(synth_root, out, "train.epochs=10", *stopping, "eval.at_end=false"), tmp_path)
    s = summary(out)
    assert s["epochs_run"] == 3 and s["best_epoch"] == 0 and s["stopped_epoch"] == 2
