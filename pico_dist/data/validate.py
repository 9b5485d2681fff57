"""`pico-dist check-data ROOT`: validate every tool/split of a SurgRIPE-layout root.

Each problem names its file and what is wrong; the report is a table (tool, split, frames, image size,
problems). Nothing is fixed silently.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from natsort import natsorted
from tqdm import tqdm

from pico_dist.data.surgripe import (
    DataError,
    FrameFiles,
    check_K,
    check_pose,
    frame_suffixes,
    list_frames,
    missing_files,
    read_camera_config,
    read_model_points,
)


@dataclass
class SplitReport:
    """Validation result of one <TOOL>/<SPLIT> folder."""

    tool: str
    split: str
    frames: int = 0
    image_size: tuple[int, int] | None = None  # (W, H) px
    problems: list[str] = field(default_factory=list)


def find_splits(root: Path) -> list[tuple[str, str]]:
    """(tool, split) for every <root>/<TOOL>/<SPLIT>/ folder holding image/, mask/, pose/ or config.yaml."""
    found = []
    for tool_dir in natsorted((p for p in root.iterdir() if p.is_dir()), key=lambda p: p.name):
        for split_dir in natsorted((p for p in tool_dir.iterdir() if p.is_dir()), key=lambda p: p.name):
            markers = ("image", "mask", "pose", "config.yaml")
            if any((split_dir / m).exists() for m in markers):
                found.append((tool_dir.name, split_dir.name))
    return found


def _check_frame(
    files: FrameFiles, missing: list[tuple[str, Path]], image_size: tuple[int, int] | None, problems: list[str]
) -> tuple[int, int] | None:
    """Check one frame's image, mask and pose (``missing``: the absent ones, with the path each would have);
    append problems; return the image size (W, H) if readable."""
    problems.extend(f"{path}: {kind} file is missing" for kind, path in missing)
    size = None
    if files.image is not None:
        img = cv2.imread(str(files.image), cv2.IMREAD_COLOR)
        if img is None:
            problems.append(f"{files.image}: image cannot be decoded")
        else:
            size = (img.shape[1], img.shape[0])
            if image_size is not None and size != image_size:
                problems.append(f"{files.image}: size {size[0]}x{size[1]} differs from the split's {image_size}")
    if files.mask is not None:
        mask = cv2.imread(str(files.mask), cv2.IMREAD_UNCHANGED)
        if mask is None:
            problems.append(f"{files.mask}: mask cannot be decoded")
        else:
            msize = (mask.shape[1], mask.shape[0])
            if size is not None and msize != size:
                problems.append(f"{files.mask}: mask size {msize[0]}x{msize[1]} differs from image {size[0]}x{size[1]}")
            if not np.any(mask):
                problems.append(f"{files.mask}: mask is empty")
    if files.pose is not None:
        try:
            pose = np.load(files.pose, allow_pickle=False)
        except Exception as e:  # noqa: BLE001
            problems.append(f"{files.pose}: cannot read pose ({e})")
        else:
            problems.extend(f"{files.pose}: {p}" for p in check_pose(np.asarray(pose, dtype=np.float64)))
    return size


def check_split(split_dir: Path, tool: str, split: str, progress: bool = False) -> SplitReport:
    """Validate one split folder: pairing, decoding, shapes, poses, masks, K, joint.npy."""
    report = SplitReport(tool, split)
    K = None
    model_file = "joint.npy"
    try:
        K, _, model_file = read_camera_config(split_dir / "config.yaml")
    except DataError as e:
        report.problems.append(str(e))
    try:
        read_model_points(split_dir / model_file)
    except DataError as e:
        report.problems.append(str(e))
    frames = list_frames(split_dir)
    report.frames = len(frames)
    if not frames:
        report.problems.append(f"{split_dir}: no frames found (image/, mask/, pose/ are empty or missing)")
    suffixes = frame_suffixes(frames)
    for f in tqdm(frames, desc=f"{tool}/{split}", disable=not progress, leave=False):
        size = _check_frame(f, missing_files(split_dir, f, suffixes), report.image_size, report.problems)
        if report.image_size is None and size is not None:
            report.image_size = size
    if K is not None:
        report.problems.extend(f"{split_dir / 'config.yaml'}: {p}" for p in check_K(K, report.image_size))
    return report


def require_root(root: str | Path) -> Path:
    """root as a Path; raises DataError unless it is an existing folder."""
    root = Path(root)
    if root.is_file():
        raise DataError(f"{root}: is a file, not a data folder (expected <root>/<TOOL>/<SPLIT>/image/0.png ...)")
    if not root.is_dir():
        raise DataError(f"{root}: data folder does not exist")
    return root


def check_dataset(root: str | Path, progress: bool = False) -> list[SplitReport]:
    """Validate every tool/split under root; raises DataError if root is no folder or holds no split."""
    root = require_root(root)
    splits = find_splits(root)
    if not splits:
        raise DataError(f"{root}: no <TOOL>/<SPLIT>/ folders found (expected e.g. LND/TRAIN/image/0.png)")
    return [check_split(root / t / s, t, s, progress=progress) for t, s in splits]


def format_report(reports: list[SplitReport]) -> str:
    """The table (tool, split, frames, image size, problems) followed by every problem, one a line."""
    header = f"{'tool':<8} {'split':<10} {'frames':>7} {'image size':>11} {'problems':>9}"
    lines = [header, "-" * len(header)]
    for r in reports:
        size = f"{r.image_size[0]}x{r.image_size[1]}" if r.image_size else "-"
        lines.append(f"{r.tool:<8} {r.split:<10} {r.frames:>7} {size:>11} {len(r.problems):>9}")
    problems = [p for r in reports for p in r.problems]
    if problems:
        lines += ["", f"{len(problems)} problem(s):"] + [f"  {p}" for p in problems]
    else:
        lines += ["", "no problems found"]
    return "\n".join(lines)
