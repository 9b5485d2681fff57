"""Bad input to the commands that write data sets and start sweeps, as a table: (kind, command, exit code, message
fragment). Each row runs the command's own ``main`` in this process (the parsing, checks and error reporting of the
real entry point, without a Python start per row) and asserts one line on stderr that names the file or key, no
traceback, nothing started (no Ray) and, where a folder is given, that it is byte-identical afterwards.

The reader's own table (every field of every file it reads) is tests/test_reader_errors.py; the training, export
and evaluation commands' is tests/test_config_errors.py; the real subprocesses are tests/test_cli_errors.py and
tests/test_no_overwrite.py."""

from __future__ import annotations

import importlib.util
import time
from collections.abc import Callable
from dataclasses import dataclass

import pytest
from helpers import ROOT, error_line, tree_digest

ABLATION_CONFIG = str(ROOT / "configs" / "smoke.yaml")


def _script_main(name: str) -> Callable[[list[str]], int]:
    spec = importlib.util.spec_from_file_location(f"sweeps_{name}", ROOT / "sweeps" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.main


def pico_dist(argv: list[str]) -> int:
    from pico_dist.cli import main

    return main(argv)


COMMANDS: dict[str, Callable[[list[str]], int]] = {
    "pico-dist": pico_dist,
    "ablation.py": lambda argv: _script_main("ablation")(argv),
    "loss_weights.py": lambda argv: _script_main("loss_weights")(argv),
}


@dataclass(frozen=True)
class Case:
    """One kind of bad input: ``argv`` with ``{data}`` (a valid synthetic set), ``{theirs}`` (a folder holding
    someone else's files, which must stay byte-identical), ``{tmp}`` (a new folder) filled in."""

    kind: str
    command: str
    argv: tuple[str, ...]
    code: int
    fragment: str


SWEEP = ("--config", ABLATION_CONFIG, "--out", "{tmp}/sweeps")
ONE_TRIAL = ("--data", "{data}", *SWEEP, "--presets", "rt", "--tools", "LND", "--seeds", "1")
CASES = [
    # nothing is destroyed
    Case("synth into someone's data set", "pico-dist", ("synth", "--out", "{theirs}", "--tools", "LND"), 1,
         "{theirs}: exists and is not empty; pico-dist synth writes only into a new or empty folder "
         "(--overwrite replaces it)"),
    Case("synth onto a file", "pico-dist", ("synth", "--out", "{theirs}/notes.txt"), 1, "is a file, not a folder"),
    Case("smoke sweep with --data someone's set", "ablation.py", ("--smoke", "--data", "{theirs}", *SWEEP), 1,
         "{theirs}/LND/TRAIN: --data holds no LND TRAIN split; --smoke reads --data and never writes into it"),
    Case("smoke sweep with a mistyped --data", "ablation.py", ("--smoke", "--data", "{tmp}/typo", *SWEEP), 1,
         "{tmp}/typo/LND/TRAIN: --data holds no LND TRAIN split"),
    # checked before Ray or MLflow start
    Case("unknown config key in a sweep", "ablation.py", ("--data", "{data}", *SWEEP, "train.foo=1"), 2, "train.foo"),
    Case("unknown tool in a sweep", "ablation.py", ("--data", "{data}", *SWEEP, "--tools", "XYZ"), 1,
         "{data}/XYZ/TRAIN: split folder does not exist"),
    Case("unknown preset in a sweep", "ablation.py", ("--data", "{data}", *SWEEP, "--presets", "nope"), 1,
         "unknown preset(s) ['nope']"),
    Case("misspelt eval split in a sweep", "ablation.py", ("--data", "{data}", *SWEEP, "eval.splits=[TSET]"), 1,
         "{data}/LND/TSET: split folder does not exist (found: TEST, TEST_OCC, TRAIN)"),
    Case("missing data root of a sweep", "ablation.py", ("--data", "{tmp}/nowhere", *SWEEP), 1,
         "{tmp}/nowhere: data folder does not exist"),
    Case("zero seeds", "ablation.py", ("--data", "{data}", *SWEEP, "--seeds", "0"), 2,
         "argument --seeds: expected an integer >= 1, got 0"),
    Case("zero concurrent trials", "ablation.py", ("--data", "{data}", *SWEEP, "--max-concurrent", "0"), 2,
         "argument --max-concurrent: expected an integer >= 1"),
    Case("negative CPUs per trial", "ablation.py", ("--data", "{data}", *SWEEP, "--cpus-per-trial", "-1"), 2,
         "argument --cpus-per-trial: expected a number > 0"),
    Case("zero search trials", "loss_weights.py", ("--data", "{data}", *SWEEP, "--trials", "0"), 2,
         "argument --trials: expected an integer >= 1, got 0"),
    Case("weight bounds reversed", "loss_weights.py", ("--data", "{data}", *SWEEP, "--low", "5", "--high", "1"), 1,
         "weight bounds must satisfy 0 < low < high"),
    Case("unknown objective", "loss_weights.py", ("--data", "{data}", *SWEEP, "--objective", "accuracy"), 1,
         "objective 'accuracy'"),
    Case("override typo in a search", "loss_weights.py", ("--data", "{data}", *SWEEP, "train.epochs=many"), 2,
         "train.epochs"),
    # nothing hangs
    Case("unreachable tracking server of a sweep", "ablation.py",
         (*ONE_TRIAL, "--tracking-uri", "http://127.0.0.1:9"), 3,
         "MLflow tracking server http://127.0.0.1:9 cannot be reached"),
    Case("unsupported tracking URI of a sweep", "ablation.py",
         (*ONE_TRIAL, "--tracking-uri", "foo://bar"), 1,
         "tracking URI foo://bar"),
]  # fmt: skip


@pytest.mark.parametrize("case", CASES, ids=[c.kind for c in CASES])
def test_bad_input(case: Case, synth_root, someone_elses_set, tmp_path, capsys, monkeypatch) -> None:
    import ray

    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    theirs = someone_elses_set
    fill = {"data": str(synth_root), "theirs": str(theirs), "tmp": str(tmp_path)}
    argv = [a.format(**fill) for a in case.argv]
    before, data_before = tree_digest(theirs), tree_digest(synth_root)
    start = time.perf_counter()
    try:
        code = COMMANDS[case.command](argv)
    except SystemExit as e:  # argparse's own errors
        code = e.code
    elapsed = time.perf_counter() - start
    err = capsys.readouterr().err
    line = error_line(err, prefix="")  # "error: …" or "config error: …"; exactly one, no traceback
    assert code == case.code, err
    assert case.fragment.format(**fill) in line
    assert tree_digest(theirs) == before and tree_digest(synth_root) == data_before
    assert not ray.is_initialized()
    assert not (tmp_path / "sweeps").exists() or not any((tmp_path / "sweeps").rglob("tune"))
    assert elapsed < 30, f"{case.kind}: {elapsed:.0f} s before the error"
