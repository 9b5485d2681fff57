"""`pico-dist data-summary ROOT`: what a data set holds, and how good its pseudo-depth is.

Per tool/split: frame count, depth range of the poses, mask area, and — where exact depth exists (the
synthetic extra depth/<i>.npy) — the pseudo-depth error against it. Per tool: the joint's self-similarity (the
smallest mean nearest-neighbour residual of joint.npy over rotations of at least 30°, `pico_dist.geometry.symmetry`)
and its symmetry group; the pose prior and occlusion profile a synthetic set was generated with
(synth.json); and, where a split has its ``occlusion.csv`` (the synthetic sets), the distribution of the share of the
joint hidden per frame (1 - visible mask pixels / pixels of the joint alone; the own shaft's share included).

Every file is read by the validating reader (`pico_dist.data.surgripe`): a bad config.yaml (e.g. a zero focal
length), pose or depth file is a one-line `DataError` naming it, never a ``nan`` in the table.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pico_dist.data.config import PseudoDepthConfig
from pico_dist.data.model_symmetry import model_self_similarity, model_symmetry
from pico_dist.data.pseudo_depth import pseudo_depth
from pico_dist.data.surgripe import DataError, SurgRIPESplit, read_depth
from pico_dist.data.validate import find_splits

#: Per split of a synthetic set: ``frame,hidden_share,occluder`` (one row per frame, in index order).
OCCLUSION_FILE = "occlusion.csv"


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
        exact = read_depth(f.depth)
        H, W = exact.shape
        pd = pseudo_depth(split.model_points, split.pose(i), split.K, (W, H), params)
        errors.append(pseudo_depth_error(pd, exact))
    if not errors:
        raise FileNotFoundError(f"{split.dir}/depth: no exact depth files to compare with")
    return PseudoDepthError(*(_nanmean([getattr(e, k) for e in errors]) for k in PseudoDepthError.__annotations__))


def _nanmean(values: list[float]) -> float:
    """Mean of the finite values; NaN (without numpy's empty-slice warning) when there is none."""
    finite = [v for v in values if np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")


def _depth_error_text(e: PseudoDepthError) -> tuple[str, str]:
    """The table's pseudo-depth error (mm) and coverage cells; ``no overlap`` where no frame's pseudo-depth meets its
    exact depth (the mean would be NaN)."""
    if not np.isfinite(e.mean_abs_mm):
        return "no overlap", f"{e.coverage:.1%}"
    return f"{e.mean_abs_mm:.2f} (median {e.median_abs_mm:.2f})", f"{e.coverage:.1%}"


def symmetry_lines(root: Path, tools: list[str]) -> list[str]:
    """One line per tool: self-similarity (mm, the rotation that gives it) and the symmetry group (its name and
    size, or its continuous axis: `pico_dist.geometry.symmetry.Symmetry.describe`)."""
    header = f"{'tool':<6} {'self-similarity mm':>19} {'at':>24} {'sampling floor mm':>18} {'symmetry group':>30}"
    lines = ["joint.npy: smallest mean nearest-neighbour residual over rotations of at least 30°", header]
    lines.append("-" * len(header))
    for tool in tools:
        split = next(SurgRIPESplit(root, t, n) for t, n in find_splits(root) if t == tool)
        s = model_self_similarity(split.model_points)
        at = f"{s.angle_deg:.0f}° about ({s.axis[0]:+.2f}, {s.axis[1]:+.2f}, {s.axis[2]:+.2f})"
        group = model_symmetry(split.model_points).describe()
        lines.append(f"{tool:<6} {s.residual_mm:>19.3f} {at:>24} {s.floor_mm:>18.3f} {group:>30}")
    return lines


def prior_line(root: Path) -> str | None:
    """The pose prior of a synthetic data set (from synth.json), or None for another data set."""
    info = root / "synth.json"
    if not info.is_file():
        return None
    prior = json.loads(info.read_text()).get("pose_prior", {})
    ranges = ", ".join(f"{k} {v}" for k, v in prior.items() if k != "prior")
    return f"synthetic, pose prior {prior.get('prior', '?')}: {ranges}"


def occlusion_line(root: Path) -> str | None:
    """The occlusion profile of a synthetic data set's TEST_OCC (from synth.json), or None when not recorded."""
    info = root / "synth.json"
    occ = json.loads(info.read_text()).get("occlusion") if info.is_file() else None
    if not occ:
        return None
    lo, hi = occ["hidden_range"]
    kinds = ", ".join(f"{k} {v:.0%}" for k, v in occ["kinds"].items() if v > 0)
    return f"TEST_OCC occlusion profile {occ['profile']}: {lo:.0%}-{hi:.0%} of the joint hidden; {kinds}"


@dataclass(frozen=True)
class OcclusionTable:
    """A split's ``occlusion.csv``: hidden share (N,) float in [0, 1] and occluder kind (N,) per frame."""

    hidden_share: np.ndarray
    occluder: list[str]


def read_occlusion_table(split_dir: Path) -> OcclusionTable | None:
    """``split_dir/occlusion.csv``, or None without one; DataError naming the file and line when malformed."""
    path = split_dir / OCCLUSION_FILE
    if not path.is_file():
        return None
    lines = path.read_text().splitlines()
    if not lines or lines[0].strip() != "frame,hidden_share,occluder":
        raise DataError(f"{path}: expected the header 'frame,hidden_share,occluder'")
    shares, kinds = [], []
    for n, line in enumerate(lines[1:], start=2):
        fields = line.split(",")
        try:
            frame, share = int(fields[0]), float(fields[1])
        except (ValueError, IndexError):
            raise DataError(f"{path}:{n}: expected 'frame,hidden_share,occluder', got {line!r}") from None
        if len(fields) != 3 or frame != n - 2 or not 0.0 <= share <= 1.0:
            raise DataError(f"{path}:{n}: expected frame {n - 2}, a hidden share in [0, 1] and a kind, got {line!r}")
        shares.append(share)
        kinds.append(fields[2])
    return OcclusionTable(np.array(shares, dtype=np.float64), kinds)


def hidden_share_lines(root: Path, splits: list[tuple[str, str]]) -> list[str]:
    """One line per split with an ``occlusion.csv``: min / quartiles / max of the hidden share and the occluder
    kinds' counts; empty when no split has one."""
    quantiles = " ".join(f"{q:>6}" for q in ("min", "q1", "median", "q3", "max"))
    header = f"{'tool':<6} {'split':<9} {'frames':>6} {quantiles}  occluders"
    lines = []
    for tool, name in splits:
        table = read_occlusion_table(root / tool / name)
        if table is None or len(table.occluder) == 0:
            continue
        q = np.quantile(table.hidden_share, [0.0, 0.25, 0.5, 0.75, 1.0])
        kinds, counts = np.unique(table.occluder, return_counts=True)
        kind_txt = ", ".join(f"{k} {c}" for k, c in zip(kinds, counts, strict=True))
        values = " ".join(f"{v:>6.3f}" for v in q)
        lines.append(f"{tool:<6} {name:<9} {len(table.occluder):>6} {values}  {kind_txt}")
    if not lines:
        return []
    title = "hidden share of the joint per frame (occlusion.csv: 1 - visible pixels / pixels of the joint alone)"
    return [title, header, "-" * len(header)] + lines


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
            err_txt, cov_txt = _depth_error_text(split_pseudo_depth_error(split, max_frames=max_frames_for_depth))
        lines.append(
            f"{tool:<6} {name:<9} {len(split):>6} {f'{z.min():.0f}-{z.max():.0f}':>15} "
            f"{int(np.median(areas)):>17} {err_txt:>22} {cov_txt:>9}"
        )
    if symmetry:
        lines += [""] + symmetry_lines(root, sorted({t for t, _ in splits}))
    hidden = hidden_share_lines(root, splits)
    if hidden:
        lines += [""] + hidden
    extra = [line for line in (prior_line(root), occlusion_line(root)) if line]
    if extra:
        lines += [""] + extra
    return "\n".join(lines)
