"""`pico-dist check-data ROOT`: validate every tool/split of a SurgRIPE-layout root.

Each problem names its file and what is wrong; the report is a table (tool, split, frames, image size,
problems). Nothing is fixed silently. Checked per split: config.yaml (its schema and K, `pico_dist.data.surgripe.
read_camera`), joint.npy, and per frame the image, mask, pose and the optional depth/<i>.npy; an image's size against
the one K was calibrated for when config.yaml states it (``cam.image_width``/``cam.image_height``; skipped when it
does not, as in the organisers' files), else against the split's first image.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from natsort import natsorted
from tqdm import tqdm

from pico_dist.data.camera_config import DEFAULT_MODEL_FILE
from pico_dist.data.surgripe import (
    Camera,
    DataError,
    FrameFiles,
    check_K,
    frame_suffixes,
    image_size_problem,
    list_frames,
    missing_files,
    read_camera,
    read_depth,
    read_model_points,
    read_pose,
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


@dataclass(frozen=True)
class _Expected:
    """What a split's frames must agree with: its camera (None when config.yaml is unreadable) and the size (W, H) px
    of the split's first readable image."""

    camera: Camera | None
    first_size: tuple[int, int] | None


def _size_problem(image: Path, size: tuple[int, int], expected: _Expected) -> str | None:
    """The image's size against the calibrated one (when config.yaml states it), else against the first image's."""
    if expected.camera is not None and expected.camera.image_size is not None:
        return image_size_problem(image, size, expected.camera)
    if expected.first_size is not None and size != expected.first_size:
        return f"{image}: size {size[0]}x{size[1]} differs from the split's {expected.first_size}"
    return None


def _check_image(path: Path, expected: _Expected, problems: list[str]) -> tuple[int, int] | None:
    """Decode the image, check its size; return its size (W, H) px, None when unreadable."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        problems.append(f"{path}: image cannot be decoded")
        return None
    size = (img.shape[1], img.shape[0])
    wrong = _size_problem(path, size, expected)
    if wrong:
        problems.append(wrong)
    return size


def _check_mask(path: Path, image_size: tuple[int, int] | None, problems: list[str]) -> None:
    """Decode the mask; its size must be the image's and it must not be empty."""
    mask = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if mask is None:
        problems.append(f"{path}: mask cannot be decoded")
        return
    msize = (mask.shape[1], mask.shape[0])
    if image_size is not None and msize != image_size:
        problems.append(f"{path}: mask size {msize[0]}x{msize[1]} differs from image {image_size[0]}x{image_size[1]}")
    if not np.any(mask):
        problems.append(f"{path}: mask is empty")


def _check_data_file(read: Callable[[], object], problems: list[str]) -> None:
    """Run a reader; its DataError (which names the file) becomes a problem."""
    try:
        read()
    except DataError as e:
        problems.append(str(e))


def _check_frame(
    files: FrameFiles, missing: list[tuple[str, Path]], expected: _Expected, problems: list[str]
) -> tuple[int, int] | None:
    """Check one frame's image, mask, pose and depth (``missing``: the absent ones, with the path each would have);
    append problems; return the image size (W, H) px if readable."""
    problems.extend(f"{path}: {kind} file is missing" for kind, path in missing)
    size = _check_image(files.image, expected, problems) if files.image is not None else None
    if files.mask is not None:
        _check_mask(files.mask, size, problems)
    pose, depth = files.pose, files.depth
    if pose is not None:
        _check_data_file(lambda: read_pose(pose), problems)
    if depth is not None:
        _check_data_file(lambda: read_depth(depth, size), problems)
    return size


def check_split(split_dir: Path, tool: str, split: str, progress: bool = False) -> SplitReport:
    """Validate one split folder: config.yaml, joint.npy, pairing, decoding, sizes, poses, masks, depth, K."""
    report = SplitReport(tool, split)
    config = split_dir / "config.yaml"
    camera = None
    try:
        camera = read_camera(config)
    except DataError as e:
        report.problems.append(str(e))
    model_file = camera.model_file if camera is not None else DEFAULT_MODEL_FILE
    _check_data_file(lambda: read_model_points(split_dir / model_file), report.problems)
    frames = list_frames(split_dir)
    report.frames = len(frames)
    if not frames:
        report.problems.append(f"{split_dir}: no frames found (image/, mask/, pose/ are empty or missing)")
    suffixes = frame_suffixes(frames)
    for f in tqdm(frames, desc=f"{tool}/{split}", disable=not progress, leave=False):
        expected = _Expected(camera, report.image_size)
        size = _check_frame(f, missing_files(split_dir, f, suffixes), expected, report.problems)
        if report.image_size is None and size is not None:
            report.image_size = size
    if camera is not None:
        report.problems.extend(f"{config}: {p}" for p in check_K(camera.K, report.image_size))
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
