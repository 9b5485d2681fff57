"""`pico-dist data-summary ROOT`: what a data set holds, and how good its pseudo-depth is.

Per tool/split: frame count, depth range of the poses, mask area, and — where exact depth exists (the
synthetic extra depth/<i>.npy) — the pseudo-depth error against it. Per tool: the joint's self-similarity (the
smallest mean nearest-neighbour residual of joint.npy over rotations of at least 30°, `pico_dist.geometry.symmetry`)
and the size of its symmetry group; and the pose prior a synthetic set was generated with (synth.json).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pico_dist.data.model_symmetry import model_self_similarity
from pico_dist.data.pseudo_depth import PseudoDepthConfig, pseudo_depth
from pico_dist.data.surgripe import SurgRIPESplit
from pico_dist.data.validate import find_splits


@dataclass(frozen=True)
class PseudoDepthError:
    """Pseudo-depth vs exact depth of one frame: mean/median |error| mm on pixels where both exist,
    coverage = share of exact-depth pixels that have pseudo-depth, spill = share of pseudo pixels without."""

    mean_abs_mm: float
    median_abs_mm: float
    coverage: float
    spill: float


def pseudo_depth_error(pseudo_mm: np.ndarray, exact_mm: np.ndarray, exclude_border_px: int = 0) -> PseudoDepthError:
    """Compare pseudo_mm (H,W) with exact_mm (H,W), 0 = no depth in both."""
    p, e = pseudo_mm > 0, exact_mm > 0
    both = p & e
    if not both.any():
        return PseudoDepthError(float("nan"), float("nan"), 0.0, 1.0 if p.any() else 0.0)
    err = np.abs(pseudo_mm[both] - exact_mm[both])
    return PseudoDepthError(
        float(err.mean()), float(np.median(err)), float(both.sum() / e.sum()), float((p & ~e).sum() / max(p.sum(), 1))
    )


def split_pseudo_depth_error(
    split: SurgRIPESplit, params: PseudoDepthConfig = PseudoDepthConfig(), max_frames: int | None = None
) -> PseudoDepthError:
    """Mean over the (first ``max_frames``) frames of a split with exact depth (depth/<i>.npy) of
    `pseudo_depth_error`."""
    errors = []
    for i, f in enumerate(split.frames[:max_frames]):
        if f.depth is None:
            continue
        exact = np.load(f.depth)
        H, W = exact.shape
        pd = pseudo_depth(split.model_points, split.pose(i), split.K, (W, H), params)
        errors.append(pseudo_depth_error(pd, exact))
    if not errors:
        raise FileNotFoundError(f"{split.dir}/depth: no exact depth files to compare with")
    return PseudoDepthError(
        *(float(np.nanmean([getattr(e, k) for e in errors])) for k in PseudoDepthError.__annotations__)
    )


def symmetry_lines(root: Path, tools: list[str]) -> list[str]:
    """One line per tool: self-similarity (mm, the rotation that gives it) and the symmetry group's size."""
    header = f"{'tool':<6} {'self-similarity mm':>19} {'at':>24} {'sampling floor mm':>18} {'symmetry group':>15}"
    lines = ["joint.npy: smallest mean nearest-neighbour residual over rotations of at least 30°", header]
    lines.append("-" * len(header))
    for tool in tools:
        split = next(SurgRIPESplit(root, t, n) for t, n in find_splits(root) if t == tool)
        s = model_self_similarity(split.model_points)
        at = f"{s.angle_deg:.0f}° about ({s.axis[0]:+.2f}, {s.axis[1]:+.2f}, {s.axis[2]:+.2f})"
        group = len(split.symmetries)
        lines.append(
            f"{tool:<6} {s.residual_mm:>19.3f} {at:>24} {s.floor_mm:>18.3f} "
            f"{(str(group) + (' (identity)' if group == 1 else '')):>15}"
        )
    return lines


def prior_line(root: Path) -> str | None:
    """The pose prior of a synthetic data set (from synth.json), or None for another data set."""
    info = root / "synth.json"
    if not info.is_file():
        return None
    prior = json.loads(info.read_text()).get("pose_prior", {})
    ranges = ", ".join(f"{k} {v}" for k, v in prior.items() if k != "prior")
    return f"synthetic, pose prior {prior.get('prior', '?')}: {ranges}"


def summarise(root: str | Path, max_frames_for_depth: int = 8, symmetry: bool = True) -> str:
    """A table of every tool/split under root, then the joints' self-similarity (``symmetry``)."""
    root = Path(root)
    header = (
        f"{'tool':<6} {'split':<9} {'frames':>6} {'z mm (min-max)':>15} {'mask px (median)':>17} "
        f"{'pseudo-depth |err| mm':>22} {'coverage':>9}"
    )
    lines = [header, "-" * len(header)]
    splits = find_splits(root)
    for tool, name in splits:
        split = SurgRIPESplit(root, tool, name)
        z = np.array([split.pose(i)[2, 3] for i in range(len(split))])
        areas = [int(split[i].mask.sum()) for i in range(min(len(split), 16))]
        err_txt, cov_txt = "-", "-"
        if split.frames[0].depth is not None:
            e = split_pseudo_depth_error(split, max_frames=max_frames_for_depth)
            err_txt, cov_txt = f"{e.mean_abs_mm:.2f} (median {e.median_abs_mm:.2f})", f"{e.coverage:.1%}"
        lines.append(
            f"{tool:<6} {name:<9} {len(split):>6} {f'{z.min():.0f}-{z.max():.0f}':>15} "
            f"{int(np.median(areas)):>17} {err_txt:>22} {cov_txt:>9}"
        )
    if symmetry:
        lines += [""] + symmetry_lines(root, sorted({t for t, _ in splits}))
    prior = prior_line(root)
    if prior:
        lines += ["", prior]
    return "\n".join(lines)
