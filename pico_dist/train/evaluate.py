"""Evaluation on test splits: the official metrics, predictions in the organisers' layout, results tables beside the
published figures with a trivial baseline row, per-frame errors, the error-decomposition plot.

The headline crops with the crop detector's boxes, as the paper does at test time (``detector``); the ground-truth
mask boxes (``mask``) are always evaluated too, as an upper bound. Without a detector the headline falls back to the
mask boxes, with one warning line, and every table says so. Poses come from one of two sources:

- a checkpoint in PyTorch (`CheckpointPoses`: the training crops of `PICODataset`, the PyTorch detector);
- an exported folder on ONNX Runtime (`ExportedPoses`: `PoseRuntime`, the code path of `pico-dist infer` and of the
  organisers' harness, `pico_dist.infer.harness.Estimator`), so that its numbers are the harness's.

``pico-dist evaluate --checkpoint C --detector D --data ROOT`` or ``pico-dist evaluate --model EXPORT --data ROOT``.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import torch
from torch.utils.data import DataLoader
from tqdm.auto import tqdm

from pico_dist.data.crop import BoxSource, mask_box, mask_box_source
from pico_dist.data.dataset import PICODataset
from pico_dist.data.surgripe import SurgRIPESplit, read_mask, require_splits
from pico_dist.geometry.pose_encoding import predicted_pose
from pico_dist.geometry.rotations import project_to_so3
from pico_dist.metrics import PoseMetrics, pose_metrics
from pico_dist.models import PICO
from pico_dist.reports.plots import error_decomposition_plot
from pico_dist.reports.published import split_key
from pico_dist.reports.tables import (
    error_analysis_table,
    results_heading,
    results_table,
    to_markdown,
    write_csv,
    write_table,
)
from pico_dist.train.config import JobConfig
from pico_dist.train.model_state import load_trained_model

if TYPE_CHECKING:
    from pico_dist.detect.detector import Detector

#: The crop box sources, headline first when it is available.
BOX_SOURCE_NAMES = ("detector", "mask")


def box_source_from_config(cfg: JobConfig) -> BoxSource:
    """The crop box source named by ``eval.box_source``: ``mask``, the ground-truth mask bbox + margin; ``detector``,
    the most confident box of the detector ``eval.detector`` + the same margin (squared as the crops are)."""
    if cfg.eval.box_source == "mask":
        return mask_box_source(cfg.data.margin_px, cfg.data.square)
    if cfg.eval.box_source == "detector":
        from pico_dist.detect.detector import detector_box_source, load_detector

        if not cfg.eval.detector:
            raise ValueError("eval.box_source=detector needs eval.detector=<detector.pt> (pico-dist train-detector)")
        return detector_box_source(load_detector(cfg.eval.detector), cfg.data.margin_px, cfg.data.square)
    raise ValueError(f"eval.box_source={cfg.eval.box_source!r} is not available (known: mask, detector)")


def headline_box_source(box_source: str, have_detector: bool) -> str:
    """The headline's box source: ``box_source``, except ``detector`` without a detector, which falls back to
    ``mask`` with one warning line on stderr (the tables then name the mask boxes)."""
    if box_source not in BOX_SOURCE_NAMES:
        raise ValueError(f"eval.box_source={box_source!r} is not available (known: {', '.join(BOX_SOURCE_NAMES)})")
    if box_source == "detector" and not have_detector:
        print(
            "warning: eval.box_source=detector but no detector is set (eval.detector=<detector.pt>, or --detector): "
            "the headline crops with ground-truth mask boxes, an upper bound, not the paper's test-time protocol",
            file=sys.stderr,
        )
        return "mask"
    return box_source


def evaluated_box_sources(headline: str) -> tuple[str, ...]:
    """The headline, then ``mask`` (the upper bound) when the headline is not already the mask boxes."""
    return (headline,) if headline == "mask" else (headline, "mask")


# ------------------------------------------------------------------------------------------------ pose sources


class PoseSource(Protocol):
    """Something that predicts the poses of a split's frames with crops from a box source."""

    #: What computes the poses, for the tables ("PyTorch checkpoint", "ONNX Runtime fp32 graph (pose.onnx)").
    label: str

    def predict(self, split: SurgRIPESplit, boxes: str) -> tuple[list[str], np.ndarray]:
        """(frame names, P_pred (N,3,4) float64 mm) of every frame of ``split``, in its order."""
        ...


def check_device(device: str | torch.device, what: str = "device") -> torch.device:
    """``device`` as a torch.device when this machine has it; else one line naming it (``what``, e.g.
    ``--device``): ``--device cuda: CUDA is not available on this machine (torch 2.14.1 sees no GPU)``."""
    try:
        d = torch.device(device)
    except (RuntimeError, ValueError, TypeError) as e:
        raise ValueError(f"{what} {device}: not a torch device (cpu, cuda, cuda:<index>)") from e
    if d.type == "cuda":
        if not torch.cuda.is_available():
            why = "is built without CUDA" if torch.version.cuda is None else "sees no GPU"
            torch_version = f"torch {torch.__version__} {why}"
            raise ValueError(f"{what} {device}: CUDA is not available on this machine ({torch_version})")
        n = torch.cuda.device_count()
        if d.index is not None and d.index >= n:
            have = "cuda:0" if n == 1 else f"cuda:0 ... cuda:{n - 1}"
            raise ValueError(f"{what} {device}: this machine has {n} CUDA device{'s' * (n != 1)} ({have})")
    elif d.type == "mps":
        if not torch.backends.mps.is_available():
            raise ValueError(f"{what} {device}: MPS is not available on this machine (torch {torch.__version__})")
    elif d.type != "cpu":
        raise ValueError(f"{what} {device}: evaluation runs on cpu or cuda (cuda:<index>), not {d.type}")
    return d


@torch.no_grad()
def predict_poses(
    model: PICO, dataset: PICODataset, batch_size: int = 16, device: str | torch.device = "cpu", progress: bool = True
) -> tuple[list[str], np.ndarray]:
    """(frame names, P_pred (N,3,4) mm) over a dataset, through the decoder-free path."""
    model = model.to(device).eval()
    names, poses = [], []
    loader = DataLoader(dataset, batch_size=batch_size, shuffle=False)
    for batch in tqdm(loader, desc=f"predict {dataset.split.tool}/{dataset.split.split}", disable=not progress):
        batch = {k: v.to(device) if torch.is_tensor(v) else v for k, v in batch.items()}
        out = {k: v.float() for k, v in model.forward_pose(batch["image"]).items()}
        poses.append(predicted_pose(out, batch).double().cpu())
        names += list(batch["name"])
    return names, torch.cat(poses).numpy()


@dataclass
class CheckpointPoses:
    """A checkpoint's model in PyTorch on the training crops (`PICODataset`); detector boxes from ``detector`` (a
    `pico_dist.detect.detector.Detector`) + the training margin, squared as the training crops are."""

    model: PICO
    cfg: JobConfig
    detector: Detector | None = None
    device: str | torch.device = "cpu"
    cache_dir: str | Path | None = None
    label: str = "PyTorch checkpoint"

    def predict(self, split: SurgRIPESplit, boxes: str) -> tuple[list[str], np.ndarray]:
        source = None  # None: the mask box + margin, through the frame cache
        if boxes == "detector":
            from pico_dist.detect.detector import detector_box_source

            if self.detector is None:
                raise ValueError("detector boxes need a detector (eval.detector=<detector.pt>)")
            source = detector_box_source(self.detector, self.cfg.data.margin_px, self.cfg.data.square)
        ds = PICODataset(split, config=self.cfg.data, cache_dir=self.cache_dir, box_source=source, with_depth=False)
        return predict_poses(self.model, ds, self.cfg.eval.batch_size, self.device)


class ExportedPoses:
    """An exported folder on ONNX Runtime through `PoseRuntime`: frames read by `pico_dist.infer.frames.read_frame`
    and detector boxes as `pico-dist infer` and the organisers' `Estimator` make them (the same calls); mask boxes
    from the split's masks + the exported margin. ``precision``: auto (INT8 when exported, as the harness), fp32 or
    int8. Poses use the exported camera K, as the harness does (a warning line when the split's K differs)."""

    def __init__(
        self, model_dir: str | Path, precision: str = "auto", batch_size: int = 16, threads: int | None = None
    ):
        from pico_dist.infer.runtime import PoseRuntime

        self.runtime = PoseRuntime(model_dir, precision, threads)
        self.batch_size = batch_size
        self._checked_K: set[Path] = set()  # splits whose K was compared with the exported one
        int8 = self.runtime.pose_file.name == self.runtime.spec.pose_int8_file
        self.label = f"ONNX Runtime {'INT8' if int8 else 'fp32'} graph ({self.runtime.pose_file.name})"

    def _check_K(self, split: SurgRIPESplit) -> None:
        """One warning line per split whose camera is not the exported one."""
        if split.dir not in self._checked_K and not np.allclose(split.K, self.runtime.K, rtol=1e-6, atol=1e-6):
            print(
                f"warning: {split.dir / 'config.yaml'}: K differs from the exported model's "
                f"({self.runtime.model_dir / 'model.json'}); the poses use the exported K, as the harness does",
                file=sys.stderr,
            )
        self._checked_K.add(split.dir)

    def predict(self, split: SurgRIPESplit, boxes: str) -> tuple[list[str], np.ndarray]:
        from pico_dist.infer.frames import read_frame

        self._check_K(split)
        spec, poses = self.runtime.spec, []
        n, step = len(split), self.batch_size
        for start in tqdm(range(0, n, step), desc=f"predict {split.tool}/{split.split} ({boxes} boxes)", leave=False):
            files = split.frames[start : start + step]
            rgbs = [read_frame(f.image).pixels() for f in files]  # DataError for an unreadable one
            if boxes == "detector":
                poses += [e.P for e in self.runtime.estimate(rgbs)]
            else:
                crop_boxes = [mask_box(read_mask(f.mask), spec.margin_px, spec.square) for f in files]
                poses += list(self.runtime.poses(self.runtime.crops(rgbs, crop_boxes), crop_boxes))
        return split.names, np.stack(poses).astype(np.float64)


# ------------------------------------------------------------------------------------------------ the report


def mean_training_pose(split: SurgRIPESplit) -> np.ndarray:
    """The trivial baseline: the mean TRAIN translation and the rotation nearest the mean TRAIN rotation (3,4)."""
    P = np.stack([split.pose(i) for i in range(len(split))])
    R = project_to_so3(torch.from_numpy(P[:, :, :3].mean(0))).numpy()
    return np.concatenate([R, P[:, :, 3].mean(0)[:, None]], axis=1)


def write_predictions(out_root: Path, tool: str, split: str, names: list[str], P_pred: np.ndarray) -> Path:
    """Predictions as <out_root>/<TOOL>/<SPLIT>/pose/<name>.npy, 3x4 float64, like the ground truth."""
    d = out_root / tool / split / "pose"
    d.mkdir(parents=True, exist_ok=True)
    for name, P in zip(names, P_pred, strict=True):
        np.save(d / f"{name}.npy", P.astype(np.float64))
    return d


def frames_table(names: list[str], m: PoseMetrics) -> list[dict]:
    """One row per frame, for bootstrapping: ``name``, then `PoseMetrics.per_frame_table`'s columns, the pass
    flags as 0/1."""
    rows = m.per_frame_table()
    if len(names) != len(rows):
        raise ValueError(f"{len(names)} frame names for {len(rows)} frames of metrics")
    flags = lambda r: {k: int(v) if isinstance(v, bool) else v for k, v in r.items()}  # noqa: E731
    return [{"name": n, **flags(r)} for n, r in zip(names, rows, strict=True)]


def split_metrics(split: SurgRIPESplit, P_pred: np.ndarray) -> PoseMetrics:
    """The official metrics of P_pred (N,3,4) mm against the split's ground truth, frame i with frame i."""
    P_gt = np.stack([split.pose(i) for i in range(len(split))])
    return pose_metrics(P_pred, P_gt, split.model_points, split.diameter_mm, split.K, split.symmetries)


@dataclass
class SplitEvaluation:
    """One split: ``metrics`` with the headline's boxes, ``metrics_mask`` with the mask boxes (the same object when
    the headline is the mask boxes), the baseline, and the files written (``frames_csv`` per box source)."""

    split: str
    key: str
    metrics: PoseMetrics
    baseline: PoseMetrics
    table_md: Path
    table_csv: Path
    predictions: Path
    metrics_mask: PoseMetrics | None = None
    frames_csv: dict[str, Path] = field(default_factory=dict)


@dataclass
class EvalReport:
    tool: str
    out_dir: Path
    splits: list[SplitEvaluation] = field(default_factory=list)
    plot: Path | None = None
    analysis_md: Path | None = None
    markdown: str = ""
    # The MLflow run that trained the checkpoint, and its configured tracking URI (None: the default one)
    mlflow_run_id: str | None = None
    tracking_uri: str | None = None
    box_source: str = "mask"  # the headline's: detector | mask
    poses_from: str = "PyTorch checkpoint"

    def flat_metrics(self) -> dict[str, float]:
        """``test/<key>/<metric>`` (headline), ``test_mask/<key>/<metric>`` (mask boxes), ``baseline/<key>/...``."""
        out = {}
        for s in self.splits:
            out.update({f"test/{s.key}/{k}": v for k, v in s.metrics.as_dict().items()})
            if s.metrics_mask is not None:
                out.update({f"test_mask/{s.key}/{k}": v for k, v in s.metrics_mask.as_dict().items()})
            out.update({f"baseline/{s.key}/{k}": v for k, v in s.baseline.as_dict().items()})
        return out

    def summary(self) -> dict[str, Any]:
        """``{split_key: {"ours": headline metrics, "baseline": ...}}``."""
        return {s.key: {"ours": s.metrics.as_dict(), "baseline": s.baseline.as_dict()} for s in self.splits}

    def summary_mask(self) -> dict[str, Any]:
        """``{split_key: {"ours": metrics with the ground-truth mask boxes}}``."""
        return {s.key: {"ours": s.metrics_mask.as_dict()} for s in self.splits if s.metrics_mask is not None}

    def against_baseline(self) -> dict[str, dict[str, list[str]]]:
        """Per split: the metrics on which this model is better / worse than the mean-pose baseline."""
        lower = (
            "trans_error_mm",
            "rot_error_deg",
            "rot_error_sym_deg",
            "add_mean_mm",
            "adds_mean_mm",
            "xy_error_mm",
            "z_error_mm",
        )
        higher = ("add_10", "adds_10", "proj2d_5px", "cmd5")
        out = {}
        for s in self.splits:
            ours, base = s.metrics.as_dict(), s.baseline.as_dict()
            better = [k for k in lower if ours[k] < base[k]] + [k for k in higher if ours[k] > base[k]]
            worse = [k for k in lower if ours[k] > base[k]] + [k for k in higher if ours[k] < base[k]]
            out[s.key] = {"better": better, "worse": worse}
        return out

    def files(self) -> list[Path]:
        paths = [p for s in self.splits for p in (s.table_md, s.table_csv, *s.frames_csv.values())]
        return paths + [p for p in (self.plot, self.analysis_md, self.out_dir / "results.md") if p is not None]


def evaluate_split(
    source: PoseSource, split: SurgRIPESplit, headline: str, baseline_pose: np.ndarray, out_dir: Path
) -> tuple[SplitEvaluation, str]:
    """One split with every box source of `evaluated_box_sources`: predictions (the headline's), per-frame CSVs,
    the results table; returns it and its Markdown section."""
    key = split_key(split.tool, split.split)
    metrics: dict[str, PoseMetrics] = {}
    frames_csv: dict[str, Path] = {}
    for boxes in evaluated_box_sources(headline):
        names, P_pred = source.predict(split, boxes)
        metrics[boxes] = split_metrics(split, P_pred)
        frames_csv[boxes] = write_csv(frames_table(names, metrics[boxes]), out_dir / f"frames_{boxes}_{key}.csv")
        if boxes == headline:  # the organisers' layout holds one pose per frame: the headline's
            pred_dir = write_predictions(out_dir / "predictions", split.tool, split.split, names, P_pred)
    base = split_metrics(split, np.broadcast_to(baseline_pose, (len(split), 3, 4)).copy())
    upper = metrics["mask"] if headline != "mask" else None
    rows = results_table(split.tool, split.split, metrics[headline], base, boxes=headline, upper_bound=upper)
    heading = results_heading(key, len(split), headline, source.label, upper is not None)
    md, csv = write_table(rows, out_dir / f"results_{split.tool}_{split.split}", heading=heading)
    ev = SplitEvaluation(split.split, key, metrics[headline], base, md, csv, pred_dir, metrics["mask"], frames_csv)
    return ev, f"{heading}\n\n{to_markdown(rows)}"


def evaluate_poses(
    source: PoseSource,
    data_root: str | Path,
    tool: str,
    splits: list[str],
    out_dir: str | Path,
    headline: str,
    skip_missing: bool = False,
    train_split: str = "TRAIN",
) -> EvalReport:
    """Metrics, predictions, tables and the plot for each split of ``splits`` under ``data_root/tool``, with the
    ``headline`` box source (detector | mask) and the mask boxes beside it."""
    train, test_splits = require_splits(data_root, tool, splits, train_split, skip_missing)
    return evaluate_read_splits(source, train, test_splits, out_dir, headline)


def evaluate_read_splits(
    source: PoseSource, train: SurgRIPESplit, test_splits: list[SurgRIPESplit], out_dir: str | Path, headline: str
) -> EvalReport:
    """`evaluate_poses` on splits `require_splits` has read: ``train`` for the mean-pose baseline, each of
    ``test_splits`` evaluated."""
    tool = train.tool
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    baseline_pose = mean_training_pose(train)
    report = EvalReport(tool, out_dir, box_source=headline, poses_from=source.label)
    sections = []
    for split in test_splits:
        ev, section = evaluate_split(source, split, headline, baseline_pose, out_dir)
        report.splits.append(ev)
        sections.append(section)
    if report.splits:
        sections.append(_error_analysis(report, headline))
    verdict = _against_baseline_section(report, headline)
    if verdict:
        sections.append(verdict)
    report.markdown = "\n\n".join(sections)
    (out_dir / "results.md").write_text(report.markdown + "\n")
    return report


def _error_analysis(report: EvalReport, headline: str) -> str:
    """The error-decomposition plot and table of the report's splits (into ``report``); returns the Markdown
    section."""
    per_split = {s.key: s.metrics for s in report.splits}
    report.plot = error_decomposition_plot(per_split, report.out_dir / "error_decomposition.png")
    analysis = error_analysis_table(per_split)
    report.analysis_md, _ = write_table(analysis, report.out_dir / "error_analysis")
    return (
        f"### Error decomposition ({headline} boxes; xy and z error against ADD; published: the paper's "
        "analysis)\n\n" + to_markdown(analysis)
    )


def _against_baseline_section(report: EvalReport, headline: str) -> str | None:
    """The Markdown section saying, per split, where the model beats the mean-pose baseline; None without splits."""
    verdict = [
        f"- {key}: better than the mean-pose baseline on {', '.join(v['better']) or 'nothing'}; "
        f"worse on {', '.join(v['worse']) or 'nothing'}"
        for key, v in report.against_baseline().items()
    ]
    return f"### Against the baseline ({headline} boxes)\n\n" + "\n".join(verdict) if verdict else None


def evaluate_model(
    model: PICO,
    cfg: JobConfig,
    data_root: str | Path,
    tool: str,
    splits: list[str],
    out_dir: str | Path,
    device: str | torch.device = "cpu",
    box_source: str | None = None,
    detector: str | Path | None = None,
    skip_missing: bool = False,
    cache_dir: str | Path | None = None,
    train_split: str = "TRAIN",
) -> EvalReport:
    """`evaluate_poses` of a PyTorch model. ``detector``: a ``detector.pt`` or its folder (default
    ``cfg.eval.detector``); ``box_source``: the headline's (default ``detector`` when ``detector`` is given, else
    ``cfg.eval.box_source``)."""
    box_source = box_source or ("detector" if detector is not None else cfg.eval.box_source)
    detector = detector if detector is not None else cfg.eval.detector
    headline = headline_box_source(box_source, bool(detector))
    det = None
    if headline == "detector":
        from pico_dist.detect.detector import load_detector

        assert detector  # `headline_box_source` gives "detector" only with one
        det = load_detector(detector)
    source = CheckpointPoses(model, cfg, det, device, cache_dir)
    return evaluate_poses(source, data_root, tool, splits, out_dir, headline, skip_missing, train_split)


def evaluate_checkpoint(
    checkpoint: str | Path,
    data_root: str | Path,
    tool: str,
    splits: list[str],
    out_dir: str | Path,
    device: str | torch.device = "cpu",
    **kw,
) -> EvalReport:
    """`evaluate_model` of a checkpoint with its training config (``kw``: `evaluate_model`'s options); the device,
    the checkpoint and the splits (`evaluate_poses`' first step) are checked before any frame is read."""
    device = check_device(device)
    model, cfg, ckpt = load_trained_model(checkpoint)
    report = evaluate_model(model, cfg, data_root, tool, splits, out_dir, device=device, **kw)
    if cfg.tracking.enabled:
        report.mlflow_run_id, report.tracking_uri = ckpt.get("mlflow_run_id"), cfg.tracking.tracking_uri
    return report


def evaluate_export(
    model_dir: str | Path,
    data_root: str | Path,
    tool: str,
    splits: list[str],
    out_dir: str | Path,
    precision: str = "auto",
    box_source: str = "detector",
    batch_size: int = 16,
    threads: int | None = None,
    skip_missing: bool = False,
    train_split: str = "TRAIN",
) -> EvalReport:
    """`evaluate_poses` of an exported folder on ONNX Runtime: what the organisers' harness runs (`ExportedPoses`),
    its own detector's boxes as the headline unless ``box_source="mask"``."""
    train, test_splits = require_splits(data_root, tool, splits, train_split, skip_missing)  # before the graphs load
    source = ExportedPoses(model_dir, precision, batch_size, threads)
    headline = headline_box_source(box_source, True)
    return evaluate_read_splits(source, train, test_splits, out_dir, headline)
