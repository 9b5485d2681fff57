"""`pico-dist export`: a trained run -> the real-time path's folder (ONNX graphs, model.json), checked and logged.

``export_checkpoint`` does the work on a checkpoint: the decoder-free graph (``pose.onnx``), parity with PyTorch
on TEST frames (an error when beyond `PARITY_TOLERANCE`), optionally INT8 (``pose_int8.onnx``, calibrated on TRAIN
crops, its accuracy change on TEST), the detector (``detector.onnx``), the model points and ``model.json``.
``export_run`` takes the checkpoint from an MLflow run and logs the result back to it, registered with an alias.

The folder is written whole or not at all (`pico_dist.io.staged_folder`): a non-empty folder the export did not
create is refused before anything is loaded, unless ``overwrite``; a failed or interrupted export (parity beyond the
tolerance, a killed process) leaves the old folder, or nothing, where it was.
"""

from __future__ import annotations

import json
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pico_dist.data.dataset import PICODataset
from pico_dist.data.surgripe import SurgRIPESplit
from pico_dist.export.folder import EXPORT, refuse_out
from pico_dist.export.onnx_graph import PoseGraph, export_onnx, export_pose
from pico_dist.export.parity import ParityReport, check_parity
from pico_dist.export.quantize import Int8Report, calibration_crops, int8_accuracy, quantize_pose
from pico_dist.export.runs import ChosenRun, log_export, run_checkpoint, tagged_checkpoint
from pico_dist.infer.session import ort_session
from pico_dist.infer.spec import DetectorSpec, ModelSpec, write_spec
from pico_dist.io import staged_folder
from pico_dist.train.config import JobConfig
from pico_dist.train.model_state import load_trained_model

MODEL_POINTS = 2048  # model points kept for drawing the projected model


class ParityError(ValueError):
    """The exported graph's outputs or poses differ from PyTorch's beyond the tolerance."""


@dataclass
class ExportOptions:
    """data_root: the data set of the parity frames, calibration and INT8 evaluation (default: the run's
    ``data.root``); detector: a ``detector.pt`` (or its folder) to export beside the pose graph."""

    data_root: str | None = None
    detector: str | None = None
    int8: bool = False
    parity_frames: int = 16
    calibration_frames: int = 64
    int8_split: str = "TEST"
    model_name: str | None = None  # registered model name; default pico-<tool>
    alias: str = "champion"
    progress: bool = True
    threads: int | None = None  # onnxruntime intra-op threads of the checks (None: one per core)


@dataclass
class ExportReport:
    model_dir: Path
    spec: ModelSpec
    parity: ParityReport
    int8: Int8Report | None = None
    run: ChosenRun | None = None
    registered: dict[str, Any] = field(default_factory=dict)
    alias: str = "champion"

    def metrics(self) -> dict[str, float]:
        """What is logged to the run: ``export/parity/*`` and ``export/int8_delta/*``."""
        out = {f"export/parity/{k}": v for k, v in self.parity.poses.items()}
        if self.int8 is not None:
            out.update({f"export/int8_delta/{k}": v for k, v in self.int8.delta.items()})
            out.update({f"export/int8_pose_difference/{k}": v for k, v in self.int8.pose_difference.items()})
        return out

    def summary_lines(self) -> list[str]:
        """What `pico-dist export` prints."""
        d, p = self.model_dir, self.parity.poses
        lines = [
            f"exported {d / self.spec.pose_file} ({self.spec.encoder}, {self.spec.image_size} px, rotation "
            f"{self.spec.rotation}; outputs {', '.join(self.spec.output_names)}) and {d / 'model.json'}",
            f"parity with PyTorch on {self.parity.frames} TEST frames: poses differ by at most "
            f"{p['rotation_deg_max']:.2g} deg / {p['translation_mm_max']:.2g} mm (tolerance "
            f"{self.parity.tolerance['pose_rotation_deg']} deg / {self.parity.tolerance['pose_translation_mm']} mm)",
        ]
        if self.int8 is not None:
            q = self.int8
            change = ", ".join(f"{k} {v:+.3f}" for k, v in q.delta.items())
            lines.append(f"INT8 {d / 'pose_int8.onnx'}: change on {q.split} ({q.frames} frames), INT8 - fp32: {change}")
        if self.spec.detector is not None:
            lines.append(f"detector {d / self.spec.detector.file} ({self.spec.detector.input_width}x"
                         f"{self.spec.detector.input_height} input)")  # fmt: skip
        if self.run is not None:
            names = ", ".join(f"{n} v{v}" for n, v in self.registered.items())
            lines.append(f"logged to MLflow run {self.run.run_id}; registered {names} with alias @{self.alias}")
        return lines


def eval_dataset(cfg: JobConfig, root: str, split: str, frames: int | None = None) -> PICODataset:
    """Crops of the first ``frames`` frames (all: None) of ``split``, ground-truth mask boxes, no augmentation."""
    s = SurgRIPESplit(root, cfg.data.tool, split)
    indices = list(range(len(s) if frames is None else min(frames, len(s))))
    return PICODataset(s, indices, cfg.data, cfg.data.cache_dir, with_depth=False)


def model_spec(cfg: JobConfig, split: SurgRIPESplit, int8: bool, detector: DetectorSpec | None) -> ModelSpec:
    d = cfg.data
    return ModelSpec(
        tool=d.tool,
        encoder=cfg.model.encoder,
        rotation=cfg.model.rotation,
        image_size=d.image_size,
        margin_px=d.margin_px,
        square=d.square,
        scale_invariant_z=d.scale_invariant_z,
        allocentric=d.allocentric,
        K=split.K.tolist(),
        diameter_mm=split.diameter_mm,
        pose_int8_file="pose_int8.onnx" if int8 else None,
        output_names=PoseGraph.names_for(cfg.model.rotation),
        detector=detector,
    )


def export_detector(path: str | Path, model_dir: Path) -> DetectorSpec:
    """The trained detector (``detector.pt``) as ``model_dir/detector.onnx``: resized uint8 RGB frames in,
    probabilities out, dynamic batch."""
    from pico_dist.detect.detector import load_detector
    from pico_dist.detect.model import OUTPUT_STRIDE, DetectorGraph

    det = load_detector(path)
    c = det.config
    example = torch.zeros(2, c.input_height, c.input_width, 3, dtype=torch.uint8)
    export_onnx(DetectorGraph(det.net), example, model_dir / "detector.onnx", "frames", ["prob"])
    iou = _detector_iou(path)
    return DetectorSpec("detector.onnx", c.input_width, c.input_height, OUTPUT_STRIDE, c.threshold, c.join_px, iou)


def _detector_iou(path: str | Path) -> dict[str, Any]:
    p = Path(path)
    report = (p if p.is_dir() else p.parent) / "detector.json"
    return json.loads(report.read_text()).get("iou", {}) if report.is_file() else {}


def write_model_points(split: SurgRIPESplit, path: Path, n: int = MODEL_POINTS) -> Path:
    pts = split.model_points
    choice = np.random.default_rng(0).choice(len(pts), min(n, len(pts)), replace=False)
    np.save(path, pts[np.sort(choice)].astype(np.float32))
    return path


def run_int8(cfg: JobConfig, root: str, model_dir: Path, opts: ExportOptions, fp32_session) -> Int8Report:
    """``pose_int8.onnx`` calibrated on TRAIN crops and its accuracy change on ``opts.int8_split`` (``exceeded`` lists
    what is beyond `INT8_BOUND`; the command line warns)."""
    crops = calibration_crops(eval_dataset(cfg, root, cfg.data.train_split), opts.calibration_frames)
    int8_path = quantize_pose(model_dir / "pose.onnx", model_dir / "pose_int8.onnx", crops)
    test = eval_dataset(cfg, root, opts.int8_split)
    report = int8_accuracy(fp32_session, ort_session(int8_path, opts.threads), test, test.split, opts.progress)
    (model_dir / "int8.json").write_text(json.dumps(report.as_dict(), indent=2))
    return report


def check_inputs(cfg: JobConfig, root: str, opts: ExportOptions) -> SurgRIPESplit:
    """The splits the export reads (TEST for parity and the model points; with INT8, the calibration's TRAIN split
    and ``opts.int8_split``) and the detector, before any graph is written; returns the TEST split."""
    needed = ["TEST"] + ([cfg.data.train_split, opts.int8_split] if opts.int8 else [])
    splits = {name: SurgRIPESplit(root, cfg.data.tool, name) for name in dict.fromkeys(needed)}
    if opts.detector:
        from pico_dist.detect.detector import load_detector

        load_detector(opts.detector)
    return splits["TEST"]


def export_checkpoint(
    checkpoint: str | Path,
    model_dir: str | Path,
    opts: ExportOptions,
    overwrite: bool = False,
    run_id: str | None = None,
) -> ExportReport:
    """The real-time folder of a checkpoint (no MLflow): graphs, parity (ParityError beyond tolerance), INT8,
    detector, model points and ``model.json`` (naming ``run_id``, when given). A non-empty ``model_dir`` is refused
    first unless ``overwrite``; the folder is written whole or not at all (`staged_folder`)."""
    model_dir = refuse_out(model_dir, overwrite, {"checkpoint": checkpoint, "detector": opts.detector})
    model, cfg, _ = load_trained_model(checkpoint)
    root = opts.data_root or cfg.data.root
    refuse_out(model_dir, overwrite, {"data": root})
    test = check_inputs(cfg, root, opts)
    with staged_folder(model_dir, EXPORT, overwrite) as staging:
        export_pose(model, staging / "pose.onnx", cfg.data.image_size)
        session = ort_session(staging / "pose.onnx", opts.threads)
        test_crops = eval_dataset(cfg, root, "TEST", opts.parity_frames)
        parity = check_parity(model, session, test_crops, progress=opts.progress)
        (staging / "parity.json").write_text(json.dumps(parity.as_dict(), indent=2))
        if parity.failures:
            raise ParityError(
                f"{model_dir / 'pose.onnx'}: differs from PyTorch: {'; '.join(parity.failures)} (nothing written)"
            )
        int8 = run_int8(cfg, root, staging, opts, session) if opts.int8 else None
        detector = export_detector(opts.detector, staging) if opts.detector else None
        write_model_points(test, staging / "model_points.npy")
        spec = model_spec(cfg, test, opts.int8, detector)
        spec = replace(spec, checkpoint=str(Path(checkpoint).resolve()), run_id=run_id)
        write_spec(spec, staging)
    return ExportReport(model_dir, spec, parity, int8)


def default_model_dir(local_checkpoint: Path | None, run_id: str) -> Path:
    """``<run dir>/export`` beside a checkpoint on this machine (``<run dir>/checkpoints/best.pt``);
    ``runs/export/<run id>`` for one to download."""
    if local_checkpoint is None:
        return Path("runs") / "export" / run_id
    return local_checkpoint.resolve().parent.parent / "export"


def export_run(
    tracking_uri: str,
    chosen: ChosenRun,
    model_dir: str | Path | None,
    opts: ExportOptions,
    overwrite: bool = False,
) -> ExportReport:
    """Export the best checkpoint of MLflow run ``chosen`` (default folder: `default_model_dir`) and log it back:
    artifacts, metrics, the ONNX flavour, the registered model and its alias. The folder is refused (non-empty,
    without ``overwrite``) before the checkpoint is downloaded."""
    local = tagged_checkpoint(tracking_uri, chosen.run_id)
    model_dir = refuse_out(model_dir or default_model_dir(local, chosen.run_id), overwrite, {"checkpoint": local})
    with tempfile.TemporaryDirectory() as tmp:
        checkpoint = local or run_checkpoint(tracking_uri, chosen.run_id, tmp)
        report = export_checkpoint(checkpoint, model_dir, opts, overwrite, chosen.run_id)
    report.run = chosen
    files = {"pose": report.model_dir / "pose.onnx"}
    if report.int8 is not None:
        files["pose_int8"] = report.model_dir / "pose_int8.onnx"
    name = opts.model_name or f"pico-{report.spec.tool}"
    report.alias = opts.alias
    report.registered = log_export(
        tracking_uri, chosen.run_id, report.model_dir, files, report.metrics(), name, opts.alias
    )
    return report
