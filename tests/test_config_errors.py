"""Bad input never destroys data and never passes in silence: each case of `CASES` is a real `train.py` or
`pico-dist` command, run in a subprocess, that must fail before any work with exactly one ``error:`` line (no
traceback) naming the file, key or argument, and the documented exit code (1 bad input, an unsupported tracking URI
included; 2 a config error of `train.py`; 3 a tracking store that does not answer or is not there); a folder it
refused to write is byte for byte as it was."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import torch
from helpers import (
    BIN,
    ROOT,
    error_line,
    one_worker,
    run,
    run_failing,
    smoke_command,
    tree_digest,
    write_organisers_layout,
)

pytestmark = one_worker(__name__)  # its module-scoped fixture is built once

TRAIN = [sys.executable, str(ROOT / "train.py")]
SMOKE = [*TRAIN, "--config", str(ROOT / "configs" / "smoke.yaml")]
PICO_DIST = [str(BIN / "pico-dist")]
NO_TRACKING_ENV = {"MLFLOW_TRACKING_URI": ""}


@dataclass(frozen=True)
class Inputs:
    """What the commands read: a small data set (TRAIN and TEST, 3 frames each), a random-init ResNet-18
    checkpoint and one whose config asks ResNet-34, config files that are not configs."""

    data: Path
    checkpoint: Path
    mismatched: Path
    bad_yaml: Path
    list_yaml: Path


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Inputs:
    from realtime import random_checkpoint

    from pico_dist.train.checkpoint import load_checkpoint, save_checkpoint

    tmp = tmp_path_factory.mktemp("config_errors")
    data = write_organisers_layout(tmp / "data", n=3)
    checkpoint = random_checkpoint(data, tmp / "ckpt" / "best.pt")
    ckpt = load_checkpoint(checkpoint)
    ckpt["config"]["model"]["encoder"] = "resnet34"  # its weights stay ResNet-18's
    mismatched = save_checkpoint(tmp / "mismatched" / "best.pt", ckpt)
    bad_yaml = tmp / "bad.yaml"
    bad_yaml.write_text("data:\n  root: data/demo\n  tool: [LND\ntrain:\n  epochs: 2\n")
    list_yaml = tmp / "list.yaml"
    list_yaml.write_text("- data.root=data/demo\n- train.epochs=2\n")
    return Inputs(data, checkpoint, mismatched, bad_yaml, list_yaml)


def someone_elses_folder(root: Path, previous_run: bool = False) -> Path:
    """A folder holding files nobody here wrote; ``previous_run``: a training run's ``config.yaml`` and checkpoint."""
    root.mkdir(parents=True)
    (root / "notes.txt").write_text("keep me\n")
    (root / "sub").mkdir()
    (root / "sub" / "pose.onnx").write_bytes(b"their graph")
    if previous_run:
        (root / "config.yaml").write_text("train:\n  epochs: 50\n")
        (root / "checkpoints").mkdir()
        (root / "checkpoints" / "last.pt").write_bytes(b"fifty epochs of training")
    return root


def _device_case() -> tuple[str, str]:
    """(--device value, message): no GPU here, or more than this machine has."""
    if not torch.cuda.is_available():
        return "cuda", f"error: --device cuda: CUDA is not available on this machine (torch {torch.__version__} "
    n = torch.cuda.device_count()
    return "cuda:99", f"error: --device cuda:99: this machine has {n} CUDA device"


DEVICE, DEVICE_MESSAGE = _device_case()


@dataclass(frozen=True)
class Case:
    """``argv(inputs, tmp_path)``; ``code`` the exit code; ``fragment`` in the error line (``{tmp}``, ``{data}``,
    ``{bad}``, ``{ckpt}``, ``{mismatched}`` filled in); ``untouched``: a folder (under tmp_path) made before the run
    that must be byte-identical after it; ``absent``: a path (under tmp_path) the command must not create."""

    kind: str
    argv: Callable[[Inputs, Path], list[str]]
    code: int
    fragment: str
    env: dict[str, str] = field(default_factory=dict)
    untouched: str | None = None
    previous_run: bool = False
    absent: str | None = None
    prefix: str = "error: "


CASES = [
    Case(
        "a YAML syntax error names the file and the line",
        lambda i, t: [*TRAIN, "--config", str(i.bad_yaml)],
        2,
        "config error: {bad}: not valid YAML (line 4, column 6: did not find expected ',' or ']' while parsing a "
        "flow sequence started at line 3)",
        prefix="config error: ",
    ),
    Case(
        "a config whose top level is not a mapping",
        lambda i, t: [*TRAIN, "--config", str(i.list_yaml)],
        2,
        "the top level must be a mapping of sections (data:, model:, loss:, train:, eval:, tracking:), got a list",
        prefix="config error: ",
    ),
    Case(
        "an invalid override is the override's, and names the key",
        lambda i, t: [*SMOKE, f"data.root={i.data}", "data.max_frames=0"],
        2,
        "config error: data.max_frames: must be >= 1 (or null: every TRAIN frame), got 0 (override data.max_frames=0)",
        prefix="config error: ",
    ),
    Case(
        "a bad choice on the command line is the override's, not the file's",
        lambda i, t: [*SMOKE, f"data.root={i.data}", "train.epochs=1", "loss.preset=nope"],
        2,
        "config error: loss.preset: 'nope' is not one of ['rt', 'rt+seg', 'rt+depth', 'rt+seg+depth', 'full', "
        "'full-soft'] (override loss.preset=nope)",
        prefix="config error: ",
    ),
    Case(
        "a missing evaluation split fails before training",
        lambda i, t: smoke_command(i.data, t / "run", "eval.splits=[TSET]"),
        1,
        "error: {data}/LND/TSET: split folder does not exist (found: TEST, TRAIN); eval.splits=[TSET]",
        absent="run",
    ),
    Case(
        "a new run into a previous run's folder is refused",
        lambda i, t: smoke_command(i.data, t / "theirs"),
        1,
        "error: {tmp}/theirs: holds a previous training run (config.yaml, checkpoints/); train.output.resume=auto "
        "continues it, another train.output.dir starts a new one, --overwrite replaces it",
        untouched="theirs",
        previous_run=True,
    ),
    Case(
        "resuming a checkpoint of another encoder is one line",
        lambda i, t: smoke_command(i.data, t / "run", f"train.output.resume={i.checkpoint}", "model.encoder=resnet34"),
        1,
        "error: {ckpt}: trained with resnet18, this run's config asks resnet34 (model.encoder)",
    ),
    Case(
        "an unsupported tracking URI names it and the supported schemes",
        lambda i, t: smoke_command(i.data, t / "run", "tracking.enabled=true"),
        1,
        "error: tracking URI foo://bar ($MLFLOW_TRACKING_URI): unsupported scheme 'foo'; use sqlite:///<absolute "
        "path>, http(s)://<host>[:<port>] (an MLflow server), a database (postgresql://, mysql://, mssql://) or "
        "databricks",
        env={"MLFLOW_TRACKING_URI": "foo://bar"},
        absent="run",
    ),
    Case(
        "export refuses a non-empty folder it did not create",
        lambda i, t: [*PICO_DIST, "export", "--checkpoint", str(i.checkpoint), "--out", str(t / "theirs")],
        1,
        "error: {tmp}/theirs: exists and is not empty; pico-dist export writes only into a new or empty folder "
        "(--overwrite replaces it)",
        untouched="theirs",
    ),
    Case(
        "export from an unreachable tracking server fails in seconds",
        lambda i, t: [*PICO_DIST, "export", "--experiment", "E", "--tracking-uri", "http://127.0.0.1:9"],
        3,
        "error: MLflow tracking server http://127.0.0.1:9 cannot be reached (ConnectionError within 5 s; from "
        "--tracking-uri)",
    ),
    Case(
        "export with an unsupported tracking URI names the option",
        lambda i, t: [*PICO_DIST, "export", "--run-id", "0123abcd", "--tracking-uri", "foo://bar"],
        1,
        "error: tracking URI foo://bar (--tracking-uri): unsupported scheme 'foo'",
    ),
    Case(
        "export from a sqlite store that does not exist creates none",
        lambda i, t: [*PICO_DIST, "export", "--run-id", "0123abcd"],
        3,
        "error: tracking URI sqlite:///{tmp}/mlflow.db (default: ./mlflow.db): no MLflow store there "
        "({tmp}/mlflow.db does not exist)",
        env=NO_TRACKING_ENV,
        absent="mlflow.db",
    ),
    Case(
        "evaluate on a device this machine does not have",
        lambda i, t: (
            [*PICO_DIST, "evaluate", "--checkpoint", str(i.checkpoint), "--data", str(i.data)]
            + ["--splits", "TEST", "--device", DEVICE, "--out", str(t / "eval")]
        ),
        1,
        DEVICE_MESSAGE,
        absent="eval",
    ),
    Case(
        "evaluate on a split that does not exist",
        lambda i, t: (
            [*PICO_DIST, "evaluate", "--checkpoint", str(i.checkpoint), "--data", str(i.data)]
            + ["--splits", "TEST", "NOPE", "--out", str(t / "eval")]
        ),
        1,
        "error: {data}/LND/NOPE: split folder does not exist (found: TEST, TRAIN)",
        absent="eval",
    ),
    Case(
        "evaluate a checkpoint whose weights are not its config's encoder",
        lambda i, t: (
            [*PICO_DIST, "evaluate", "--checkpoint", str(i.mismatched), "--data", str(i.data)]
            + ["--splits", "TEST", "--out", str(t / "eval")]
        ),
        1,
        "error: {mismatched}: trained with resnet18, its config asks resnet34 (model.encoder)",
        absent="eval",
    ),
    Case(
        "train-detector on a split that does not exist",
        lambda i, t: (
            [*PICO_DIST, "train-detector", "--data", str(i.data), "--out", str(t / "det")]
            + ["--splits", "NOPE", "--epochs", "1"]
        ),
        1,
        "error: {data}/LND/NOPE: split folder does not exist (found: TEST, TRAIN)",
        absent="det",
    ),
]


@pytest.mark.parametrize("case", CASES, ids=[c.kind for c in CASES])
def test_bad_input_fails_first_in_one_line(case: Case, inputs: Inputs, tmp_path: Path) -> None:
    if case.untouched:
        someone_elses_folder(tmp_path / case.untouched, case.previous_run)
    before = tree_digest(tmp_path / case.untouched) if case.untouched else None
    start = time.perf_counter()
    proc = run_failing(case.argv(inputs, tmp_path), tmp_path, timeout=120, env=case.env)
    elapsed = time.perf_counter() - start
    assert proc.returncode == case.code, proc.stderr
    line = error_line(proc, case.prefix)
    expected = case.fragment.format(
        tmp=tmp_path, data=inputs.data, bad=inputs.bad_yaml, ckpt=inputs.checkpoint, mismatched=inputs.mismatched
    )
    assert expected in line, f"{line}\n!=\n{expected}"
    if case.untouched:
        assert tree_digest(tmp_path / case.untouched) == before
        leftovers = [p.name for p in tmp_path.iterdir() if ".partial-" in p.name or ".old-" in p.name]
        assert leftovers == []
    if case.absent:
        assert not (tmp_path / case.absent).exists()
    assert elapsed < 60  # before any work: no training, no export, no minutes of MLflow's retries


def test_a_one_frame_train_split_warns_and_the_detector_still_trains(tmp_path: Path) -> None:
    data = write_organisers_layout(tmp_path / "one", splits=("TRAIN",), n=1)
    out = tmp_path / "det"
    cmd = [*PICO_DIST, "train-detector", "--data", str(data), "--out", str(out), "--epochs", "1"]
    proc = run([*cmd, "--input-width", "64", "--input-height", "48", "--threads", "1"], tmp_path)
    warnings = [line for line in proc.stderr.splitlines() if line.startswith("warning:")]
    assert warnings == [
        f"warning: {data}/LND/TRAIN: 1 TRAIN frame, no validation frame at val_fraction 0.1: the detector trains on "
        "it and reports no TRAIN (val) IoU"
    ]
    assert "error:" not in proc.stderr and (out / "detector.pt").is_file()


def test_a_failed_export_leaves_the_old_folder_as_it_was(inputs: Inputs, tmp_path: Path, monkeypatch) -> None:
    """--overwrite on an earlier export whose new graph fails its check: the earlier folder stays, byte for byte,
    and nothing is left beside it (the export used to leave a lone pose.onnx)."""
    import pico_dist.export.pipeline as pipeline
    from pico_dist.export.parity import ParityReport

    old = someone_elses_folder(tmp_path / "export")
    before = tree_digest(old)

    def fake_export(model, path, image_size):
        Path(path).write_bytes(b"half a graph")
        return path

    failing = ParityReport(2, {"rotation_values": 1.0, "xy": 0.0, "z": 0.0}, {"rotation_deg_max": 5.0})
    monkeypatch.setattr(pipeline, "export_pose", fake_export)
    monkeypatch.setattr(pipeline, "ort_session", lambda *a, **k: None)
    monkeypatch.setattr(pipeline, "check_parity", lambda *a, **k: failing)
    monkeypatch.setattr(ParityReport, "failures", property(lambda self: ["pose_rotation_deg 5 > 0.01"]))
    opts = pipeline.ExportOptions(data_root=str(inputs.data), parity_frames=2, progress=False)
    with pytest.raises(pipeline.ParityError, match="differs from PyTorch"):
        pipeline.export_checkpoint(inputs.checkpoint, old, opts, overwrite=True)
    assert tree_digest(old) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["export"]


def test_the_encoder_is_read_from_the_weights_and_other_mismatches_are_summed_up() -> None:
    from pico_dist.models import PICO
    from pico_dist.train.checkpoint import CheckpointError
    from pico_dist.train.model_state import check_model_state, trained_encoder, trained_rotation

    states = {name: PICO(name).state_dict() for name in ("resnet18", "resnet34", "resnet50")}
    assert {name: trained_encoder(s) for name, s in states.items()} == {n: n for n in states}
    assert trained_rotation(PICO("resnet18", rotation="6d").state_dict()) == "6d"
    model = PICO("resnet18")
    with pytest.raises(CheckpointError, match=r"^c\.pt: trained with resnet50, its config asks resnet18 \("):
        check_model_state("c.pt", states["resnet50"], model, "resnet18", "9d", "its config")
    state = dict(states["resnet18"])
    del state["pose.z_head.bias"]
    state["pose.xy_head.weight"] = torch.zeros(3, 512)
    state.update({f"extra.{i}": torch.zeros(1) for i in range(5)})
    with pytest.raises(CheckpointError) as e:
        check_model_state("c.pt", state, model, "resnet18", "9d", "its config")
    assert str(e.value) == (
        "c.pt: its weights do not fit a resnet18 PICO with a 9d rotation head: keys 1 missing (pose.z_head.bias); "
        "5 unexpected (extra.0, extra.1, extra.2, ...); 1 of another shape (pose.xy_head.weight 3x512 (model 2x512))"
    )
