"""Pseudo-depth: known values, minimum depth wins, hole filling stays on the object, the cache never goes stale."""

from __future__ import annotations

import numpy as np

from pico_dist.constants import official_K
from pico_dist.data.config import PseudoDepthConfig
from pico_dist.data.pseudo_depth import PseudoDepthCache, pseudo_depth, splat_min_depth

K = official_K("LND")


def plane_points(z_mm: float, n: int = 20000, half_mm: float = 5.0, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-half_mm, half_mm, (n, 2))
    return np.column_stack([xy, np.full(n, z_mm)])


def test_fronto_parallel_plane_has_its_depth() -> None:
    pose = np.concatenate([np.eye(3), np.zeros((3, 1))], axis=1)
    d = pseudo_depth(plane_points(100.0), pose, K, (960, 540))
    assert (d > 0).sum() > 5000
    np.testing.assert_allclose(d[d > 0], 100.0, atol=1e-4)
    assert d[0, 0] == 0 and d[-1, -1] == 0  # background stays empty


def test_minimum_depth_wins() -> None:
    front, back = plane_points(90.0, seed=1), plane_points(110.0, seed=2)
    d = splat_min_depth(np.vstack([back, front]), K, (960, 540))
    df, db = splat_min_depth(front, K, (960, 540)), splat_min_depth(back, K, (960, 540))
    both = (df > 0) & (db > 0)
    assert both.sum() > 1000 and np.all(d[both] == 90.0)  # where both land, the nearer point is kept
    assert np.all(d[(df == 0) & (db > 0)] == 110.0)


def test_hole_filling_fills_inside_not_outside() -> None:
    pose = np.concatenate([np.eye(3), np.zeros((3, 1))], axis=1)
    sparse = pseudo_depth(plane_points(100.0, n=3000), pose, K, (960, 540), PseudoDepthConfig(fill_iterations=0))
    filled = pseudo_depth(plane_points(100.0, n=3000), pose, K, (960, 540), PseudoDepthConfig(fill_iterations=8))
    ys, xs = np.nonzero(sparse)
    inner = filled[ys.min() + 3 : ys.max() - 3, xs.min() + 3 : xs.max() - 3]
    assert (sparse[ys.min() + 3 : ys.max() - 3, xs.min() + 3 : xs.max() - 3] == 0).mean() > 0.2  # sparse had holes
    assert (inner == 0).mean() < 0.01  # filled has (almost) none inside
    grown = (filled > 0).sum() - (sparse > 0).sum()
    assert grown > 0 and (filled[: ys.min() - 5] == 0).all()  # no growth far outside


def test_cache_hits_and_keys(tmp_path) -> None:
    pts = plane_points(0.0, n=2000)
    pose = np.concatenate([np.eye(3), np.array([[0.0], [0.0], [100.0]])], axis=1)
    cache = PseudoDepthCache(tmp_path)
    a = cache.get(pts, pose, K, (960, 540))
    b = cache.get(pts, pose, K, (960, 540))
    assert cache.misses == 1 and cache.hits == 1 and np.array_equal(a, b)
    assert len(list(tmp_path.glob("*.npy"))) == 1
    moved = pose.copy()
    moved[2, 3] = 120.0
    assert cache.key(pts, moved, K, (960, 540)) != cache.key(pts, pose, K, (960, 540))
    assert cache.key(pts, pose, K * 1.01, (960, 540)) != cache.key(pts, pose, K, (960, 540))
    assert cache.key(pts + 1, pose, K, (960, 540)) != cache.key(pts, pose, K, (960, 540))
    other = PseudoDepthCache(tmp_path, PseudoDepthConfig(fill_iterations=2))
    assert other.key(pts, pose, K, (960, 540)) != cache.key(pts, pose, K, (960, 540))
    c = cache.get(pts, moved, K, (960, 540))
    assert cache.misses == 2 and np.abs(c[c > 0] - 120.0).max() < 1e-4


def test_error_against_exact_depth_is_small(synth_root, capsys) -> None:
    """Reports and bounds the paper's pseudo-depth against the renderer's exact depth of the joint."""
    from pico_dist.data.summary import split_pseudo_depth_error
    from pico_dist.data.surgripe import SurgRIPESplit

    split = SurgRIPESplit(synth_root, "LND", "TRAIN")
    err = split_pseudo_depth_error(split)
    with capsys.disabled():
        print(f"\npseudo-depth vs exact depth (LND TRAIN, {len(split)} frames): {err}")
    assert err.median_abs_mm < 0.5  # mm, where both have depth
    assert err.mean_abs_mm < 2.0  # boundary pixels where a far surface fills a hole dominate the mean
    assert err.coverage > 0.95  # almost every pixel of the joint gets a pseudo-depth
    assert err.spill < 0.10  # and little lands outside the joint's exact silhouette
