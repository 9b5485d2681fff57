"""Bad input on the command line: one `error: …` line naming the file or argument, a non-zero exit code and no
traceback (unless --debug / PICO_DEBUG=1), for `train.py` and every `pico-dist` subcommand; the real commands, run
in subprocesses."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch
from helpers import BIN, ROOT, accelerate_launch, error_line, run_failing, smoke_command

from pico_dist.train.cli import default_config_path

TRAIN = [sys.executable, str(ROOT / "train.py")]
PICO_DIST = [str(BIN / "pico-dist")]
NO_TRACKING_ENV = {"MLFLOW_TRACKING_URI": ""}  # paper.yaml tracks: to a sqlite file in the cwd, never a server


# ---------------------------------------------------------------------------------------------------- train.py


def test_train_missing_data_folder(tmp_path) -> None:
    missing = tmp_path / "nonexistent"
    proc = run_failing(smoke_command(missing, tmp_path / "run"), tmp_path)
    assert proc.returncode == 1
    assert error_line(proc) == (
        f"error: {missing}: data folder does not exist (expected <root>/LND/TRAIN/image/0.png ...)"
    )


def test_train_without_config_uses_the_repositorys_paper_yaml(tmp_path) -> None:
    assert default_config_path() == ROOT / "configs" / "paper.yaml" and default_config_path().is_file()
    missing = tmp_path / "nonexistent"
    proc = run_failing([*TRAIN, f"data.root={missing}"], tmp_path, env=NO_TRACKING_ENV)  # cwd: not the repo
    assert proc.returncode == 1
    assert error_line(proc).startswith(f"error: {missing}: data folder does not exist")
    if not Path("/data/SurgRIPE").exists():  # paper.yaml's data.root (the schema's default is data/demo)
        proc = run_failing(TRAIN, tmp_path, env=NO_TRACKING_ENV)
        assert error_line(proc).startswith("error: /data/SurgRIPE: data folder does not exist")


def test_train_missing_encoder_weights(organisers_root, tmp_path) -> None:
    weights = tmp_path / "nonexistent.pt"
    proc = run_failing(smoke_command(organisers_root, tmp_path / "run", f"model.encoder_weights={weights}"), tmp_path)
    assert proc.returncode == 1
    assert error_line(proc).startswith(f"error: {weights}: encoder_weights file does not exist")


def test_train_bad_override_keeps_the_config_error_style(tmp_path) -> None:
    proc = run_failing(smoke_command(tmp_path, tmp_path / "run", "train.bogus=1"), tmp_path)
    assert proc.returncode == 2
    assert error_line(proc, "config error: ").startswith("config error: train.bogus: Key 'bogus' not in 'TrainSection'")


def test_train_debug_shows_the_traceback(tmp_path) -> None:
    missing = tmp_path / "nonexistent"
    proc = run_failing(smoke_command(missing, tmp_path / "run", "--debug"), tmp_path)
    assert proc.returncode == 1
    assert "Traceback (most recent call last)" in proc.stderr and "DataError" in proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith(f"error: {missing}: data folder does not exist")


# ---------------------------------------------------------------------------------------------------- pico-dist


def test_evaluate_missing_checkpoint(tmp_path) -> None:
    ckpt = tmp_path / "runs" / "checkpoints" / "best.pt"
    proc = run_failing([*PICO_DIST, "evaluate", "--checkpoint", str(ckpt), "--data", str(tmp_path)], tmp_path)
    assert proc.returncode == 1
    assert error_line(proc) == f"error: {ckpt}: checkpoint does not exist"


@pytest.mark.parametrize("kind", ["text", "tensor"])
def test_evaluate_a_file_that_is_not_a_checkpoint(synth_root, tmp_path, kind: str) -> None:
    """On a data set with the splits (those are checked first, without torch), what the file holds is refused."""
    path = tmp_path / f"{kind}.pt"
    if kind == "text":
        path.write_text("these are not the weights you are looking for\n")
    else:
        torch.save(torch.randn(3, 3), path)
    proc = run_failing([*PICO_DIST, "evaluate", "--checkpoint", str(path), "--data", str(synth_root)], tmp_path)
    assert proc.returncode == 1
    line = error_line(proc)
    assert line.startswith(f"error: {path}: not a pico_dist checkpoint (") and line.endswith(")")
    assert "weights_only=True" in line if kind == "text" else "got Tensor" in line


def test_synth_negative_count_is_an_argument_error(tmp_path) -> None:
    proc = run_failing([*PICO_DIST, "synth", "--out", str(tmp_path / "s"), "--train", "-1"], tmp_path)
    assert proc.returncode == 2  # argparse's usage error
    line = error_line(proc, "pico-dist synth: error: ")
    assert line.endswith("argument --train: expected an integer >= 0, got -1")
    assert not (tmp_path / "s").exists()


def test_check_data_on_a_file(tmp_path) -> None:
    f = tmp_path / "SurgRIPE.zip"
    f.write_bytes(b"PK\x03\x04")
    proc = run_failing([*PICO_DIST, "check-data", str(f)], tmp_path)
    assert proc.returncode == 1
    assert error_line(proc).startswith(f"error: {f}: is a file, not a data folder")


@pytest.mark.parametrize("how", ["flag before the subcommand", "flag after it", "PICO_DEBUG=1"])
def test_pico_dist_debug_shows_the_traceback(tmp_path, how: str) -> None:
    args = {
        "flag before the subcommand": ["--debug", "check-data", "nope"],
        "flag after it": ["check-data", "--debug", "nope"],
        "PICO_DEBUG=1": ["check-data", "nope"],
    }[how]
    proc = run_failing([*PICO_DIST, *args], tmp_path, env={"PICO_DEBUG": "1" if how == "PICO_DEBUG=1" else ""})
    assert proc.returncode == 1
    assert "Traceback (most recent call last)" in proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == "error: nope: data folder does not exist"


# ---------------------------------------------------------------------------------------------------- accelerate


@pytest.mark.slow
def test_two_ranks_print_the_error_once(tmp_path) -> None:
    """Under `accelerate launch -q` with 2 ranks: our line once (main process only); torchrun's failure summary
    names it as the root cause (from the ranks' error files); -q leaves out the launcher's own traceback."""
    missing = tmp_path / "nonexistent"
    cmd = smoke_command(missing, tmp_path / "run", launcher=accelerate_launch(2, quiet=True))
    proc = run_failing(cmd, tmp_path, timeout=300)
    expected = f"error: {missing}: data folder does not exist (expected <root>/LND/TRAIN/image/0.png ...)"
    ours = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert ours == [expected], proc.stderr
    assert f"traceback : {expected}" in proc.stderr  # the launcher's "Root Cause" block
    assert "Traceback (most recent call last)" not in proc.stderr
