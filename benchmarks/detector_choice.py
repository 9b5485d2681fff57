"""Which crop detector: the small full-frame segmentation net (`pico_dist.detect`, two widths) against a torchvision
detector (Faster R-CNN, MobileNetV3-Large FPN at 320 px: the smallest torchvision detector), all from random init.

Each trains on the same TRAIN frames (resized to 256x144, the same flips / zoom / shift / brightness) for the same
wall-clock budget on this CPU, then reports the IoU of its most confident box against the ground-truth box on TEST
and TEST_OCC, and its inference time per frame (batch 1, one thread, PyTorch). docs/realtime.md ("The crop
detector") cites it.

    python benchmarks/detector_choice.py [--data data/demo] [--budget-s 150] [--out results/detector_choice.json]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import numpy as np
import torch
import torchvision
from _results import write_result

from pico_dist.data.dataset import train_val_split
from pico_dist.data.surgripe import SurgRIPESplit
from pico_dist.detect.boxes import box_iou
from pico_dist.detect.data import FrameSet, augment_frame, load_frames, tight_mask_box
from pico_dist.detect.detector import Detector, DetectorConfig
from pico_dist.detect.model import JointSegNet
from pico_dist.detect.train import detector_loss, frame_ious, training_batch

ROOT = Path(__file__).resolve().parents[1]
SIZE = (256, 144)


def train_segnet(frames: FrameSet, width: int, budget_s: float) -> tuple[JointSegNet, int]:
    """`JointSegNet` trained for ``budget_s`` seconds (constant lr 3e-3 after a short warm-up): (net, steps)."""
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    config = DetectorConfig(width=width)
    net = JointSegNet(width).train()
    opt = torch.optim.AdamW(net.parameters(), lr=3e-3, weight_decay=1e-4)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < budget_s:
        x, y = training_batch(frames, rng.choice(len(frames), 8, replace=False), rng, config)
        loss = detector_loss(net(x), y)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        steps += 1
    return net.eval(), steps


def frcnn() -> torch.nn.Module:
    return torchvision.models.detection.fasterrcnn_mobilenet_v3_large_320_fpn(
        weights=None, weights_backbone=None, num_classes=2
    )


def to_targets(frames: FrameSet, idx: np.ndarray, rng: np.random.Generator):
    """Augmented images (list of (3,H,W) in [0,1]) and their box targets (input px) for torchvision's detector."""
    images, targets = [], []
    for i in idx:
        img, mask = augment_frame(frames.images[i], frames.masks[i], rng)
        m = mask > 0.5
        if not m.any():
            continue
        images.append(torch.from_numpy(img).permute(2, 0, 1).float() / 255.0)
        box = torch.from_numpy(tight_mask_box(m)).float()[None]
        targets.append({"boxes": box, "labels": torch.ones(1, dtype=torch.int64)})
    return images, targets


def train_frcnn(frames: FrameSet, budget_s: float) -> tuple[torch.nn.Module, int]:
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    net = frcnn().train()
    opt = torch.optim.AdamW(net.parameters(), lr=1e-3, weight_decay=1e-4)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < budget_s:
        images, targets = to_targets(frames, rng.choice(len(frames), 8, replace=False), rng)
        loss = sum(net(images, targets).values())
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        steps += 1
    return net.eval(), steps


@torch.no_grad()
def frcnn_ious(net: torch.nn.Module, frames: FrameSet) -> np.ndarray:
    ious = []
    for i in range(len(frames)):
        out = net([torch.from_numpy(frames.images[i]).permute(2, 0, 1).float() / 255.0])[0]
        if len(out["boxes"]) == 0:
            ious.append(0.0)
            continue
        sx, sy = frames.frame_sizes[i][0] / SIZE[0], frames.frame_sizes[i][1] / SIZE[1]
        box = out["boxes"][int(out["scores"].argmax())].numpy() * np.array([sx, sy, sx, sy])
        ious.append(float(box_iou(box, frames.boxes[i])))
    return np.array(ious)


def per_frame_ms(fn, n: int = 20) -> float:
    fn()
    times = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", default=str(ROOT / "data" / "demo"))
    parser.add_argument("--budget-s", type=float, default=150.0, help="training wall-clock seconds per candidate")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "detector_choice.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)  # on this shared 2-core machine two threads were up to 10x slower under load
    train_split = SurgRIPESplit(args.data, "LND", "TRAIN")
    train_idx, _ = train_val_split(len(train_split), 0.1, 0)
    train = load_frames(train_split, SIZE, train_idx, progress=False)
    tests = {s: load_frames(SurgRIPESplit(args.data, "LND", s), SIZE, progress=False) for s in ("TEST", "TEST_OCC")}
    one = torch.from_numpy(tests["TEST"].images[:1])
    result: dict = {"data": args.data, "train_frames": len(train), "budget_s": args.budget_s, "candidates": {}}
    for width in (16, 8):
        net, steps = train_segnet(train, width, args.budget_s)
        det = Detector(net, DetectorConfig(width=width))
        ious = {s: frame_ious(det, f)[0] for s, f in tests.items()}
        result["candidates"][f"JointSegNet width {width}"] = {
            "steps": steps,
            "parameters": sum(p.numel() for p in net.parameters()),
            "iou": {s: float(v.mean()) for s, v in ious.items()},
            "infer_ms": per_frame_ms(lambda d=det: d.probabilities(one.numpy())),
        }
    net, steps = train_frcnn(train, args.budget_s)
    img = [one[0].permute(2, 0, 1).float() / 255.0]
    result["candidates"]["Faster R-CNN MobileNetV3-Large 320 FPN"] = {
        "steps": steps,
        "parameters": sum(p.numel() for p in net.parameters()),
        "iou": {s: float(frcnn_ious(net, f).mean()) for s, f in tests.items()},
        "infer_ms": per_frame_ms(lambda: net(img), 10),
    }
    result["load_average"] = os.getloadavg()
    write_result(result, args.out)


if __name__ == "__main__":
    main()
