"""Confidence intervals of the ablation's differences: a two-stage (hierarchical), paired percentile bootstrap.

A cell of the ablation is one preset trained with several seeds, each run evaluated on the same test frames. For
a contrast of presets (``rt+seg − rt``, or the interaction ``rt+seg+depth − rt+seg − rt+depth + rt``) the caller
forms the contrast frame by frame within each seed (every preset of a seed ran on the same frames), so that
resampling it resamples every preset with the same frame indices: the comparison is paired. One draw resamples
the seeds with replacement, then, within each drawn seed, its frames with replacement, and takes the mean over
drawn seeds of the mean over drawn frames: the statistic the table reports (the mean over seeds of each run's
test mean). The interval is the percentile interval of the draws.

Why both stages: with 3 seeds, resampling seeds alone gives 10 distinct values; resampling frames alone ignores
that another seed trains another network. Resampling both is conservative when the seeds agree (frame noise is
then counted twice, up to twice the variance), which errs towards "not resolved". It is too narrow when a few
seeds differ by more than their frame noise: a few seeds show little of their own spread
(tests/test_ablation_report.py checks the coverage on simulated sweeps). With one seed the interval is over the
test frames only: it says nothing of another seed.

Pure numpy, seeded: the same inputs and ``seed`` give the same interval.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["DRAWS", "LEVEL", "Interval", "bootstrap_means", "hierarchical_intervals", "percentile_interval"]

#: Bootstrap draws and interval level of the report.
DRAWS = 10_000
LEVEL = 0.95
#: Frame indices drawn per block (bounds the memory of one block to ~8 bytes × this).
_BLOCK = 2_000_000


@dataclass(frozen=True)
class Interval:
    """A point estimate and its percentile interval ``[low, high]`` (same unit as the values)."""

    estimate: float
    low: float
    high: float

    def sign(self) -> int:
        """+1 when the whole interval is above 0, −1 when below, 0 when it holds 0 (or is NaN)."""
        return 1 if self.low > 0 else -1 if self.high < 0 else 0

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def _check_seeds(per_seed: Sequence[np.ndarray]) -> list[np.ndarray]:
    if len(per_seed) == 0:
        raise ValueError("the bootstrap needs at least one seed")
    arrays = [np.asarray(a, dtype=np.float64) for a in per_seed]
    for i, a in enumerate(arrays):
        if a.ndim != 2 or a.shape[0] == 0:
            raise ValueError(f"seed {i}: expected an (n_frames ≥ 1, n_values) array, got shape {a.shape}")
        if a.shape[1] != arrays[0].shape[1]:
            raise ValueError(f"seed {i} has {a.shape[1]} values per frame, seed 0 has {arrays[0].shape[1]}")
        if not np.isfinite(a).all():
            raise ValueError(f"seed {i}: non-finite values in frames {np.flatnonzero(~np.isfinite(a).all(1))[:10]}")
    return arrays


def _frame_means(x: np.ndarray, m: int, rng: np.random.Generator) -> np.ndarray:
    """(m, V) means of ``m`` resamples (with replacement) of the n frames of ``x`` (n, V)."""
    n = x.shape[0]
    if n == 1:
        return np.repeat(x, m, axis=0)
    out = np.empty((m, x.shape[1]))
    rows = max(1, _BLOCK // n)
    for start in range(0, m, rows):
        b = min(rows, m - start)
        idx = rng.integers(0, n, size=(b, n)) + n * np.arange(b)[:, None]
        counts = np.bincount(idx.ravel(), minlength=b * n).reshape(b, n)  # how often each frame was drawn
        out[start : start + b] = counts @ x / n
    return out


def bootstrap_means(per_seed: Sequence[np.ndarray], draws: int = DRAWS, seed: int = 0) -> np.ndarray:
    """(draws, V) bootstrap distribution of the mean over seeds of each seed's mean over frames.

    ``per_seed``: one (n_frames, V) array per seed (V values per frame, e.g. the per-frame contrast of three
    metrics; seeds may have different frame counts). Each draw picks len(per_seed) seeds with replacement and
    resamples the frames of every pick independently.
    """
    arrays = _check_seeds(per_seed)
    if draws < 1:
        raise ValueError(f"draws must be ≥ 1, got {draws}")
    rng = np.random.default_rng(seed)
    n_seeds = len(arrays)
    picks = rng.integers(0, n_seeds, size=(draws, n_seeds))
    total = np.zeros((draws, arrays[0].shape[1]))
    for k, x in enumerate(arrays):
        rows = np.nonzero(picks == k)[0]  # one entry per pick of seed k (a draw may pick it twice)
        np.add.at(total, rows, _frame_means(x, rows.size, rng))
    return total / n_seeds


def percentile_interval(samples: np.ndarray, level: float = LEVEL) -> tuple[np.ndarray, np.ndarray]:
    """(low (V,), high (V,)): the central ``level`` percentile interval of (draws, V) samples."""
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level}")
    tail = (1.0 - level) / 2.0
    low, high = np.quantile(np.asarray(samples, dtype=np.float64), [tail, 1.0 - tail], axis=0)
    return low, high


def hierarchical_intervals(
    per_seed: Sequence[np.ndarray], draws: int = DRAWS, seed: int = 0, level: float = LEVEL
) -> list[Interval]:
    """One `Interval` per value column of ``per_seed`` (see `bootstrap_means`): the estimate is the mean over
    seeds of each seed's frame mean, the interval the bootstrap's percentile interval."""
    arrays = _check_seeds(per_seed)
    estimate = np.mean([a.mean(axis=0) for a in arrays], axis=0)
    low, high = percentile_interval(bootstrap_means(arrays, draws, seed), level)
    return [Interval(float(e), float(lo), float(hi)) for e, lo, hi in zip(estimate, low, high, strict=True)]
