"""`pico-dist train-detector`: the crop detector trained from scratch on the TRAIN masks, and its IoU per split.

The TRAIN split is divided as for the pose network (``val_fraction``, seeded); the detector learns the mask's
coverage of each output cell (BCE + soft Dice, AdamW, cosine schedule, random flips / zoom / shift / brightness).
Reported like the paper (its YOLOv5 boxes: IoU 0.77-0.89 against the ground truth): per split, the IoU of the most
confident candidate's tight box against the ground-truth mask's tight box (0 for a frame with no candidate).
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from tqdm.auto import tqdm

from pico_dist.data.dataset import train_val_split
from pico_dist.data.surgripe import SurgRIPESplit
from pico_dist.detect.boxes import best_candidate, box_iou
from pico_dist.detect.data import FrameSet, augment_frame, load_frames, target_map
from pico_dist.detect.detector import Detector, DetectorConfig, save_detector
from pico_dist.detect.model import OUTPUT_STRIDE, JointSegNet, normalise_batch


@dataclass
class DetectorReport:
    """``iou``: per split {frames, mean_iou, median_iou, iou_50 (share of frames with IoU >= 0.5), detected (share
    with a candidate), several (share with more than one candidate)}; ``path`` the saved ``detector.pt``."""

    path: Path
    config: DetectorConfig
    train_frames: int
    train_s: float
    iou: dict[str, dict[str, float]] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self), "path": str(self.path), "config": asdict(self.config)}

    def table(self) -> str:
        rows = ["| split | frames | mean IoU | median IoU | IoU >= 0.5 | detected | several candidates |"]
        rows.append("|---|---:|---:|---:|---:|---:|---:|")
        for split, r in self.iou.items():
            rows.append(
                f"| {split} | {r['frames']} | {r['mean_iou']:.3f} | {r['median_iou']:.3f} | {r['iou_50']:.2f} | "
                f"{r['detected']:.2f} | {r['several']:.2f} |"
            )
        return "\n".join(rows)


def detector_loss(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """BCE + (1 - soft Dice) per image, averaged: logits and target (B,1,h,w); Dice keeps the small joint (about 1 %
    of a frame) from drowning in background."""
    p = torch.sigmoid(logits)
    inter = (p * target).sum((1, 2, 3))
    dice = 1.0 - (2.0 * inter + 1.0) / (p.sum((1, 2, 3)) + target.sum((1, 2, 3)) + 1.0)
    return F.binary_cross_entropy_with_logits(logits, target) + dice.mean()


def training_batch(
    frames: FrameSet, idx: np.ndarray, rng: np.random.Generator, config: DetectorConfig
) -> tuple[torch.Tensor, torch.Tensor]:
    """Augmented inputs (B,3,H_in,W_in) and targets (B,1,h,w) for the frames ``idx``."""
    scale, shift = config.augment_scale, config.augment_shift
    views = [augment_frame(frames.images[i], frames.masks[i], rng, scale, shift) for i in idx]
    images = np.stack([v[0] for v in views])
    masks = np.stack([v[1] for v in views])
    return torch.from_numpy(normalise_batch(images)), torch.from_numpy(target_map(masks, OUTPUT_STRIDE))


def fit(frames: FrameSet, config: DetectorConfig, progress: bool = True) -> JointSegNet:
    """Train a `JointSegNet` from random init on ``frames`` for ``config.epochs`` epochs."""
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    net = JointSegNet(config.width)
    opt = torch.optim.AdamW(net.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    steps_per_epoch = max(1, len(frames) // config.batch_size)
    sched = torch.optim.lr_scheduler.OneCycleLR(
        opt, config.lr, total_steps=config.epochs * steps_per_epoch, pct_start=0.15
    )
    net.train()
    bar = tqdm(range(config.epochs), desc="train detector", disable=not progress)
    for _ in bar:
        order = rng.permutation(len(frames))
        for step in range(steps_per_epoch):
            x, y = training_batch(frames, order[step * config.batch_size : (step + 1) * config.batch_size], rng, config)
            loss = detector_loss(net(x), y)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
        bar.set_postfix(loss=f"{loss.item():.3f}")
    return net.eval()


def frame_ious(detector: Detector, frames: FrameSet, batch_size: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Per frame: (IoU (N,) of the most confident candidate's box with the ground-truth box, 0 when none;
    number of candidates (N,))."""
    ious, counts = [], []
    for start in range(0, len(frames), batch_size):
        images = frames.images[start : start + batch_size]
        probs = detector.probabilities(images)
        for k, prob in enumerate(probs):
            i = start + k
            W, H = frames.frame_sizes[i]
            cands = detector.from_prob(prob, (int(W), int(H)))
            best = best_candidate(cands)
            ious.append(0.0 if best is None else float(box_iou(best.box, frames.boxes[i])))
            counts.append(len(cands))
    return np.array(ious), np.array(counts)


def iou_summary(ious: np.ndarray, counts: np.ndarray) -> dict[str, float]:
    return {
        "frames": int(len(ious)),
        "mean_iou": float(ious.mean()),
        "median_iou": float(np.median(ious)),
        "iou_50": float((ious >= 0.5).mean()),
        "detected": float((counts > 0).mean()),
        "several": float((counts > 1).mean()),
    }


#: The splits the IoU is reported on by default (those of them that exist).
DEFAULT_SPLITS = ("TEST", "TEST_OCC")


def train_detector(
    root: str | Path,
    tool: str,
    out_dir: str | Path,
    config: DetectorConfig = DetectorConfig(),
    splits: tuple[str, ...] | None = None,
    progress: bool = True,
) -> DetectorReport:
    """Train on TRAIN (less its validation share), report the IoU on the validation frames and on ``splits``, write
    ``out_dir/detector.pt`` and ``out_dir/detector.json``. Every split named in ``splits`` must exist (a DataError
    naming its folder and the splits there, before training); None: those of `DEFAULT_SPLITS` that exist. A TRAIN
    split too small to leave a validation frame trains on all of it, with a warning line on stderr."""
    train_split = SurgRIPESplit(root, tool, "TRAIN")
    if splits is None:
        splits = tuple(name for name in DEFAULT_SPLITS if (Path(root) / tool / name).is_dir())
    test_splits = {name: SurgRIPESplit(root, tool, name) for name in dict.fromkeys(splits)}
    train_idx, val_idx = train_val_split(len(train_split), config.val_fraction, config.seed)
    if not val_idx and config.val_fraction > 0:
        n = len(train_split)
        print(
            f"warning: {train_split.dir}: {n} TRAIN frame{'s' * (n != 1)}, no validation frame at val_fraction "
            f"{config.val_fraction}: the detector trains on {'it' if n == 1 else 'all of them'} and reports no "
            "TRAIN (val) IoU",
            file=sys.stderr,
        )
    size = config.input_size
    start = time.perf_counter()
    net = fit(load_frames(train_split, size, train_idx, progress), config, progress)
    train_s = time.perf_counter() - start
    detector = Detector(net, config)
    sets: dict[str, tuple[SurgRIPESplit, list[int] | None]] = {"TRAIN (val)": (train_split, val_idx)} if val_idx else {}
    for name, split in test_splits.items():
        sets[name] = (split, None)
    iou = {k: iou_summary(*frame_ious(detector, load_frames(s, size, idx, progress))) for k, (s, idx) in sets.items()}
    out_dir = Path(out_dir)
    report = DetectorReport(out_dir / "detector.pt", config, len(train_idx), train_s, iou)
    save_detector(report.path, net, config, iou)
    (out_dir / "detector.json").write_text(json.dumps(report.as_dict(), indent=2))
    return report
