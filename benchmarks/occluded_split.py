"""TEST_OCC against the paper's occluded split: per occlusion profile (`pico_dist.synth.occluders`), the demo set
written and the crop detector trained as `make demo` does, its box IoU on TEST and TEST_OCC and the gap.

The paper's YOLOv5 keeps IoU 0.86 on LND occluded against 0.87 unoccluded (MBF: 0.77 against 0.89), each against the
box of the split's ground-truth mask; the goal here is a gap of at most 0.10 for the default profile. Per profile:
``pico-dist synth`` (240 / 40 / 40 LND frames, seed 0, two workers) and ``pico-dist train-detector`` (16 epochs, one
thread), the commands of `make demo`; the IoU per split from detector.json, TEST_OCC's per occluder kind, and the
hidden share per split (occlusion.csv: min, quartiles, max). TRAIN and TEST do not depend on the profile (their
files' digest is recorded), so the profiles' detectors are the same. Then the same detector on ``--more`` frames of
TEST and of TEST_OCC (indices from 0, the same seed): the gap with less sampling noise than 40 frames give.

    nice -n 10 python benchmarks/occluded_split.py [--profiles surgripe harsh] [--more 120] [--out ...]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _results import write_result

from pico_dist.data.summary import read_occlusion_table
from pico_dist.data.surgripe import SurgRIPESplit
from pico_dist.detect.data import load_frames
from pico_dist.detect.detector import load_detector
from pico_dist.detect.train import frame_ious
from pico_dist.synth.generator import generate_dataset
from pico_dist.synth.occluders import DEFAULT_OCCLUSION, OCCLUSION_PROFILES, profile_record

ROOT = Path(__file__).resolve().parents[1]
PICO_DIST = str(Path(sys.executable).parent / "pico-dist")
SYNTH = ["--tools", "LND", "--train", "240", "--test", "40", "--test-occ", "40", "--workers", "2"]  # make demo
TRAIN_DETECTOR = ["--epochs", "16", "--threads", "1"]  # make demo
PAPER_YOLOV5 = {"LND": {"TEST": 0.87, "TEST_OCC": 0.86}, "MBF": {"TEST": 0.89, "TEST_OCC": 0.77}}
GOAL_GAP = 0.10


def split_digest(root: Path, splits: tuple[str, ...] = ("TRAIN", "TEST")) -> str:
    """sha256 (16 hex) of every image/mask/pose/depth file of ``splits`` (what the detector trains and is tested on)."""
    h = hashlib.sha256()
    for split in splits:
        for sub in ("image", "mask", "pose", "depth"):
            for f in sorted((root / "LND" / split / sub).iterdir()):
                h.update(f"{split}/{sub}/{f.name}".encode())
                h.update(f.read_bytes())
    return h.hexdigest()[:16]


def hidden_share_summary(split_dir: Path) -> dict:
    """min / quartiles / max of the hidden share of a split's frames and the count of each occluder kind."""
    table = read_occlusion_table(split_dir)
    q = np.quantile(table.hidden_share, [0.0, 0.25, 0.5, 0.75, 1.0])
    kinds, counts = np.unique(table.occluder, return_counts=True)
    return {
        **{k: round(float(v), 4) for k, v in zip(("min", "q1", "median", "q3", "max"), q, strict=True)},
        "occluders": {str(k): int(c) for k, c in zip(kinds, counts, strict=True)},
    }


def frame_iou(detector_pt: Path, root: Path, split: str) -> np.ndarray:
    """IoU (N,) of the detector's most confident box with the ground-truth box, per frame of ``split``."""
    detector = load_detector(detector_pt)
    frames = load_frames(SurgRIPESplit(root, "LND", split), detector.config.input_size, progress=False)
    return frame_ious(detector, frames)[0]


def by_kind(ious: np.ndarray, split_dir: Path) -> dict:
    """Mean IoU and frame count per occluder kind of a split."""
    kinds = np.array(read_occlusion_table(split_dir).occluder)
    return {str(k): {"frames": int((kinds == k).sum()), "mean_iou": round(float(ious[kinds == k].mean()), 4)}
            for k in np.unique(kinds)}  # fmt: skip


def run_profile(work: Path, profile: str) -> dict:
    """The demo set with ``profile``'s TEST_OCC, its detector trained as `make demo` does, the IoUs."""
    root = work / profile
    subprocess.run([PICO_DIST, "synth", "--out", str(root), *SYNTH, "--occlusion", profile], check=True)
    start = time.perf_counter()
    subprocess.run(
        [PICO_DIST, "train-detector", "--data", str(root), "--out", str(root / "detector"), *TRAIN_DETECTOR], check=True
    )
    train_detector_s = time.perf_counter() - start
    report = json.loads((root / "detector" / "detector.json").read_text())
    iou = {split: round(r["mean_iou"], 4) for split, r in report["iou"].items()}
    occ_ious = frame_iou(root / "detector" / "detector.pt", root, "TEST_OCC")
    return {
        "profile": profile_record(OCCLUSION_PROFILES[profile]),
        "train_test_digest": split_digest(root),
        "train_detector_s": round(train_detector_s, 1),
        "iou": iou,
        "gap": round(iou["TEST"] - iou["TEST_OCC"], 4),
        "iou_50": {split: round(r["iou_50"], 3) for split, r in report["iou"].items()},
        "detected": {split: round(r["detected"], 3) for split, r in report["iou"].items()},
        "test_occ_by_kind": by_kind(occ_ious, root / "LND" / "TEST_OCC"),
        "hidden_share": {s: hidden_share_summary(root / "LND" / s) for s in ("TRAIN", "TEST", "TEST_OCC")},
    }


def run_more(work: Path, profiles: list[str], n: int) -> dict:
    """Each profile's detector on ``n`` TEST and ``n`` TEST_OCC frames (TEST written once: it is the same)."""
    test_root = generate_dataset(work / "more-TEST", ("LND",), {"TEST": n}, seed=0, workers=2, progress=False)
    out = {}
    for profile in profiles:
        occ_root = work / f"more-{profile}"
        generate_dataset(occ_root, ("LND",), {"TEST_OCC": n}, seed=0, workers=2, progress=False, occlusion=profile)
        detector_pt = work / profile / "detector" / "detector.pt"
        test, occ = frame_iou(detector_pt, test_root, "TEST"), frame_iou(detector_pt, occ_root, "TEST_OCC")
        out[profile] = {
            "frames": n,
            "iou": {"TEST": round(float(test.mean()), 4), "TEST_OCC": round(float(occ.mean()), 4)},
            "gap": round(float(test.mean() - occ.mean()), 4),
            "test_occ_by_kind": by_kind(occ, occ_root / "LND" / "TEST_OCC"),
            "hidden_share": hidden_share_summary(occ_root / "LND" / "TEST_OCC"),
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--profiles", nargs="+", default=list(OCCLUSION_PROFILES), choices=list(OCCLUSION_PROFILES))
    parser.add_argument("--more", type=int, default=120, help="frames of TEST and TEST_OCC, second measure (0: none)")
    parser.add_argument("--work", default=None, help="folder for the data sets and detectors (default: temporary)")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "occluded_split.json"))
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.work or tmp)
        start = time.perf_counter()
        profiles = {p: run_profile(work, p) for p in args.profiles}
        more = run_more(work, args.profiles, args.more) if args.more > 0 else {}
        wall_s = time.perf_counter() - start
    digests = {r["train_test_digest"] for r in profiles.values()}
    result = {
        "benchmark": "occluded_split",
        "load_avg_1min_at_end": round(os.getloadavg()[0], 2),
        "wall_s": round(wall_s, 1),
        "commands": {
            "synth": " ".join(["pico-dist synth --out DIR", *SYNTH, "--occlusion PROFILE"]),
            "train_detector": " ".join(["pico-dist train-detector --data DIR --out DIR/detector", *TRAIN_DETECTOR]),
        },
        "paper_yolov5_iou": PAPER_YOLOV5,
        "goal": f"TEST IoU - TEST_OCC IoU <= {GOAL_GAP} for the default profile ({DEFAULT_OCCLUSION})",
        "train_test_identical_across_profiles": len(digests) == 1,
        "profiles": profiles,
        "more_frames": more,
    }
    if DEFAULT_OCCLUSION in profiles:
        result["goal_met"] = profiles[DEFAULT_OCCLUSION]["gap"] <= GOAL_GAP
    write_result(result, args.out)


if __name__ == "__main__":
    main()
