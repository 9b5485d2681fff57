"""Evaluation of a trained checkpoint on test splits: the official metrics, predictions in the organisers'
layout, results tables beside the published figures with a trivial baseline row, the error-decomposition plot.

``pico-dist evaluate --checkpoint C --data ROOT --tool LND --splits TEST TEST_OCC``
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader
from tqdm.auto import tqdm

from pico_dist.data.crop import BoxSource
from pico_dist.data.dataset import PICODataset
from pico_dist.data.surgripe import SurgRIPESplit
from pico_dist.geometry.pose_encoding import predicted_pose
from pico_dist.geometry.rotations import project_to_so3
from pico_dist.metrics import PoseMetrics, pose_metrics
from pico_dist.models import PICO
from pico_dist.reports.plots import error_decomposition_plot
from pico_dist.reports.published import split_key
from pico_dist.reports.tables import error_analysis_table, results_table, to_markdown, write_table
from pico_dist.train.checkpoint import load_checkpoint
from pico_dist.train.config import JobConfig, config_from_dict


def box_source_from_config(cfg: JobConfig) -> BoxSource:
    """The crop box source named by ``eval.box_source``: ``mask``, the ground-truth mask bbox + margin; ``detector``,
    the most confident box of the detector ``eval.detector`` + the same margin (squared as the crops are)."""
    if cfg.eval.box_source == "mask":
        return cfg.data.mask_box_source()
    if cfg.eval.box_source == "detector":
        from pico_dist.detect.detector import detector_box_source, load_detector

        if not cfg.eval.detector:
            raise ValueError("eval.box_source=detector needs eval.detector=<detector.pt> (pico-dist train-detector)")
        return detector_box_source(load_detector(cfg.eval.detector), cfg.data.margin_px, cfg.data.square)
    raise ValueError(f"eval.box_source={cfg.eval.box_source!r} is not available (known: mask, detector)")


def load_trained_model(checkpoint: str | Path) -> tuple[PICO, JobConfig, dict[str, Any]]:
    """Model (eval mode, CPU) and the config it was trained with, from a pico_dist checkpoint."""
    ckpt = load_checkpoint(checkpoint)
    cfg = config_from_dict(ckpt["config"])
    model = PICO(cfg.model.encoder, None, cfg.model.rotation)
    model.load_state_dict(ckpt["model"])
    return model.eval(), cfg, ckpt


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


@dataclass
class SplitEvaluation:
    split: str
    key: str
    metrics: PoseMetrics
    baseline: PoseMetrics
    table_md: Path
    table_csv: Path
    predictions: Path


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

    def flat_metrics(self) -> dict[str, float]:
        out = {}
        for s in self.splits:
            out.update({f"test/{s.key}/{k}": v for k, v in s.metrics.as_dict().items()})
            out.update({f"baseline/{s.key}/{k}": v for k, v in s.baseline.as_dict().items()})
        return out

    def summary(self) -> dict[str, Any]:
        return {s.key: {"ours": s.metrics.as_dict(), "baseline": s.baseline.as_dict()} for s in self.splits}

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
        paths = [p for s in self.splits for p in (s.table_md, s.table_csv)]
        return paths + [p for p in (self.plot, self.analysis_md, self.out_dir / "results.md") if p is not None]


def evaluate_model(
    model: PICO,
    cfg: JobConfig,
    data_root: str | Path,
    tool: str,
    splits: list[str],
    out_dir: str | Path,
    device: str | torch.device = "cpu",
    box_source: BoxSource | None = None,
    skip_missing: bool = False,
    cache_dir: str | Path | None = None,
    train_split: str = "TRAIN",
) -> EvalReport:
    """Metrics, predictions, tables and the plot for each split of ``splits`` under ``data_root/tool``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    box_source = box_source or box_source_from_config(cfg)
    baseline_pose = mean_training_pose(SurgRIPESplit(data_root, tool, train_split))
    report = EvalReport(tool, out_dir)
    sections = []
    for name in splits:
        if skip_missing and not (Path(data_root) / tool / name).is_dir():
            continue
        split = SurgRIPESplit(data_root, tool, name)
        ds = PICODataset(split, config=cfg.data, cache_dir=cache_dir, box_source=box_source, with_depth=False)
        names, P_pred = predict_poses(model, ds, cfg.eval.batch_size, device)
        P_gt = np.stack([split.pose(i) for i in range(len(split))])
        G = split.symmetries
        ours = pose_metrics(P_pred, P_gt, split.model_points, split.diameter_mm, split.K, G)
        base = pose_metrics(
            np.broadcast_to(baseline_pose, P_gt.shape).copy(), P_gt, split.model_points, split.diameter_mm, split.K, G
        )
        rows = results_table(tool, name, ours, base)
        md, csv = write_table(rows, out_dir / f"results_{tool}_{name}")
        pred_dir = write_predictions(out_dir / "predictions", tool, name, names, P_pred)
        key = split_key(tool, name)
        report.splits.append(SplitEvaluation(name, key, ours, base, md, csv, pred_dir))
        sections.append(
            f"### {key} ({len(split)} frames; published figures from the PICO paper, Table 1)\n\n" + to_markdown(rows)
        )
    if report.splits:
        per_split = {s.key: s.metrics for s in report.splits}
        report.plot = error_decomposition_plot(per_split, out_dir / "error_decomposition.png")
        analysis = error_analysis_table(per_split)
        report.analysis_md, _ = write_table(analysis, out_dir / "error_analysis")
        sections.append(
            "### Error decomposition (xy and z error against ADD; published: the paper's analysis)\n\n"
            + to_markdown(analysis)
        )
    verdict = [
        f"- {key}: better than the mean-pose baseline on {', '.join(v['better']) or 'nothing'}; "
        f"worse on {', '.join(v['worse']) or 'nothing'}"
        for key, v in report.against_baseline().items()
    ]
    if verdict:
        sections.append("### Against the baseline\n\n" + "\n".join(verdict))
    report.markdown = "\n\n".join(sections)
    (out_dir / "results.md").write_text(report.markdown + "\n")
    return report


def evaluate_checkpoint(
    checkpoint: str | Path,
    data_root: str | Path,
    tool: str,
    splits: list[str],
    out_dir: str | Path,
    device: str | torch.device = "cpu",
    **kw,
) -> EvalReport:
    model, cfg, ckpt = load_trained_model(checkpoint)
    report = evaluate_model(model, cfg, data_root, tool, splits, out_dir, device=device, **kw)
    if cfg.tracking.enabled:
        report.mlflow_run_id, report.tracking_uri = ckpt.get("mlflow_run_id"), cfg.tracking.tracking_uri
    return report
