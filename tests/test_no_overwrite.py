"""Nothing a command did not write is overwritten: `pico-dist synth` refuses a non-empty --out (byte for byte untouched)
unless --overwrite, writes a whole set or nothing (an interrupted write leaves the old folder), and a smoke sweep never
writes into --data."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import tree_digest

from pico_dist.io import INCOMPLETE_MARKER, refuse_non_empty, staged_folder
from pico_dist.synth.generator import generate_dataset

ROOT = Path(__file__).resolve().parents[1]
PICO_DIST = [sys.executable, "-m", "pico_dist.cli"]


def run(cmd: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, env=env, timeout=600)


def test_synth_refuses_a_non_empty_out_and_leaves_it_byte_identical(someone_elses_set, tmp_path) -> None:
    before = tree_digest(someone_elses_set)
    proc = run([*PICO_DIST, "synth", "--out", str(someone_elses_set), "--tools", "LND", "--train", "2"], tmp_path)
    assert proc.returncode == 1
    line = proc.stderr.strip().splitlines()[-1]
    assert str(someone_elses_set) in line and "not empty" in line and "--overwrite" in line
    assert tree_digest(someone_elses_set) == before
    assert [p.name for p in someone_elses_set.parent.iterdir() if ".partial-" in p.name] == []


def test_synth_overwrite_replaces_the_folder_with_a_whole_set(someone_elses_set, tmp_path) -> None:
    proc = run(
        [*PICO_DIST, "synth", "--out", str(someone_elses_set), "--tools", "LND", "--train", "2", "--test", "0"]
        + ["--test-occ", "0", "--overwrite"],
        tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    assert not (someone_elses_set / "notes.txt").exists() and not (someone_elses_set / "MBF").exists()
    assert sorted(p.name for p in (someone_elses_set / "LND" / "TRAIN" / "pose").iterdir()) == ["0.npy", "1.npy"]
    assert not (someone_elses_set / INCOMPLETE_MARKER).exists()


def test_an_interrupted_synth_leaves_the_target_as_it_was(tmp_path, monkeypatch) -> None:
    """A render that dies half-way (here: the second frame raises) leaves no target and no staging folder."""
    import pico_dist.synth.generator as generator

    real, calls = generator._job, []

    def dying(job):
        calls.append(job)
        if len(calls) == 2:
            raise RuntimeError("killed half-way")
        return real(job)

    monkeypatch.setattr(generator, "_job", dying)
    out = tmp_path / "new"
    with pytest.raises(RuntimeError, match="half-way"):
        generate_dataset(out, ("LND",), {"TRAIN": 3}, workers=1, progress=False)
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_staged_folder_replaces_only_when_the_block_succeeds(tmp_path) -> None:
    target = tmp_path / "export"
    target.mkdir()
    (target / "old.onnx").write_text("old")
    with pytest.raises(FileExistsError, match="not empty"):
        with staged_folder(target, "export"):
            pass
    with pytest.raises(ValueError), staged_folder(target, "export", overwrite=True) as staging:
        assert (staging / INCOMPLETE_MARKER).is_file()
        (staging / "new.onnx").write_text("new")
        raise ValueError("parity failed")
    assert tree_digest(target) == {"old.onnx": hashlib.sha256(b"old").hexdigest()}
    with staged_folder(target, "export", overwrite=True) as staging:
        (staging / "new.onnx").write_text("new")
    assert sorted(p.name for p in target.iterdir()) == ["new.onnx"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["export"]  # no staging or old folder left beside it


def test_refuse_non_empty_allows_new_and_empty_folders(tmp_path) -> None:
    assert refuse_non_empty(tmp_path / "new", "synth", False) == tmp_path / "new"
    (tmp_path / "empty").mkdir()
    assert refuse_non_empty(tmp_path / "empty", "synth", False) == tmp_path / "empty"
    (tmp_path / "file").write_text("x")
    with pytest.raises(FileExistsError, match="is a file"):
        refuse_non_empty(tmp_path / "file", "synth", True)


def test_a_smoke_sweep_never_writes_into_data(someone_elses_set, tmp_path) -> None:
    """`--smoke --data DIR` on a folder without an LND set fails before Ray or MLflow start, DIR untouched."""
    before = tree_digest(someone_elses_set)
    cmd = [sys.executable, str(ROOT / "sweeps" / "ablation.py"), "--smoke", "--data", str(someone_elses_set)]
    proc = run([*cmd, "--out", str(tmp_path / "sweeps")], tmp_path)
    assert proc.returncode == 1
    line = proc.stderr.strip().splitlines()[-1]
    assert "LND" in line and "never writes" in line and str(someone_elses_set) in line
    assert tree_digest(someone_elses_set) == before
