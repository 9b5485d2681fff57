"""The symmetry group and self-similarity of a data set's model (``joint.npy``), cached on disk.

Finding the group and the self-similarity of a model of tens of thousands of points is slow
(`pico_dist.geometry.symmetry`), so each is computed once per model and kept under ``$PICO_CACHE_DIR/symmetry``
(default ``~/.cache/pico_dist/symmetry``), keyed by a hash of the points and the search settings: every run, trial
and evaluation of the same model reuses it.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np

from pico_dist.geometry.symmetry import SelfSimilarity, Symmetry, find_symmetry, self_similarity
from pico_dist.io import atomic_write

#: Bump when the search in `find_symmetry` changes, so that no stale group is reused.
_SEARCH_VERSION = "2"


def symmetry_cache_dir() -> Path:
    """$PICO_CACHE_DIR/symmetry, else ~/.cache/pico_dist/symmetry."""
    return Path(os.environ.get("PICO_CACHE_DIR", Path.home() / ".cache" / "pico_dist")) / "symmetry"


def _key(points: np.ndarray, tol: float | None) -> str:
    h = hashlib.sha256()
    a = np.ascontiguousarray(points, dtype=np.float64)
    h.update(str(a.shape).encode())
    h.update(a.tobytes())
    h.update(f"{tol}|{_SEARCH_VERSION}".encode())
    return h.hexdigest()[:32]


def _cached_array(kind: str, key: str, compute, cache_dir: str | Path | None) -> np.ndarray:
    """``compute()`` (an array), read from or written to ``<cache>/<kind>-<key>.npy``."""
    path = Path(cache_dir or symmetry_cache_dir()) / f"{kind}-{key}.npy"
    if path.is_file():
        try:
            return np.load(path, allow_pickle=False)
        except (OSError, ValueError):
            pass  # a damaged cache file is recomputed
    value = np.asarray(compute())
    atomic_write(path, lambda f: np.save(f, value))
    return value


def _symmetry_to_vector(s: Symmetry) -> np.ndarray:
    """[G, has axis, axis (3), tol, floor, residuals (G), group (9G)]: a `Symmetry` as one float array."""
    axis = np.zeros(3) if s.continuous_axis is None else s.continuous_axis
    head = [len(s.group), float(s.continuous_axis is not None), *axis, s.tol, s.floor]
    return np.concatenate([head, s.residuals, s.group.reshape(-1)])


def _symmetry_from_vector(v: np.ndarray, path: str) -> Symmetry:
    n = int(v[0]) if v.ndim == 1 and len(v) >= 7 else -1
    if n < 1 or len(v) != 7 + 10 * n:
        raise ValueError(f"{path}: symmetry cache holds an array of shape {v.shape}, not a symmetry; delete it")
    axis = v[2:5] if v[1] else None
    return Symmetry(v[7 + n :].reshape(n, 3, 3), axis, v[7 : 7 + n], float(v[5]), float(v[6]))


def model_symmetry(points: np.ndarray, tol: float | None = None, cache_dir: str | Path | None = None) -> Symmetry:
    """`pico_dist.geometry.symmetry.find_symmetry` of points (N,3) mm, read from or written to the disk cache."""
    key = _key(points, tol)
    v = _cached_array("symmetry", key, lambda: _symmetry_to_vector(find_symmetry(points, tol)), cache_dir)
    return _symmetry_from_vector(v, f"{cache_dir or symmetry_cache_dir()}/symmetry-{key}.npy")


def model_symmetry_group(
    points: np.ndarray, tol: float | None = None, cache_dir: str | Path | None = None
) -> np.ndarray:
    """(G,3,3) rotations of the model frame that map points (N,3) mm onto themselves, the identity first, for the
    symmetry-aware rotation error: `model_symmetry`'s ``metric_group`` (a continuous axis as turns every 2°)."""
    return model_symmetry(points, tol, cache_dir).metric_group()


def model_self_similarity(points: np.ndarray, cache_dir: str | Path | None = None) -> SelfSimilarity:
    """`pico_dist.geometry.symmetry.self_similarity` of points (N,3) mm (30° minimum), disk-cached."""

    def compute() -> np.ndarray:
        s = self_similarity(points)
        return np.concatenate([[s.residual_mm, s.angle_deg, s.min_angle_deg, s.floor_mm], s.axis, s.R.reshape(-1)])

    v = _cached_array("selfsim", _key(points, None), compute, cache_dir)
    return SelfSimilarity(float(v[0]), v[7:16].reshape(3, 3), v[4:7], float(v[1]), float(v[2]), float(v[3]))
