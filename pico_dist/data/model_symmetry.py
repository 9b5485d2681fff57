"""The symmetry group and self-similarity of a data set's model (``joint.npy``), cached on disk.

Finding the group takes seconds on 30,000 points (`pico_dist.geometry.symmetry`), so it is computed once per model
and kept under ``$PICO_CACHE_DIR/symmetry`` (default ``~/.cache/pico_dist/symmetry``), keyed by a hash of the points
and the search settings: every run, trial and evaluation of the same model reuses it.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np

from pico_dist.geometry.symmetry import SelfSimilarity, self_similarity, symmetry_group
from pico_dist.io import atomic_write

#: Bump when the search in `symmetry_group` changes, so that no stale group is reused.
_SEARCH_VERSION = "1"


def symmetry_cache_dir() -> Path:
    """$PICO_CACHE_DIR/symmetry, else ~/.cache/pico_dist/symmetry."""
    return Path(os.environ.get("PICO_CACHE_DIR", Path.home() / ".cache" / "pico_dist")) / "symmetry"


def _key(points: np.ndarray, tol_mm: float | None) -> str:
    h = hashlib.sha256()
    a = np.ascontiguousarray(points, dtype=np.float64)
    h.update(str(a.shape).encode())
    h.update(a.tobytes())
    h.update(f"{tol_mm}|{_SEARCH_VERSION}".encode())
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


def model_symmetry_group(
    points: np.ndarray, tol_mm: float | None = None, cache_dir: str | Path | None = None
) -> np.ndarray:
    """(G,3,3) rotations of the model frame that map points (N,3) mm onto themselves, the identity first
    (`pico_dist.geometry.symmetry.symmetry_group`), read from or written to the disk cache."""
    G = _cached_array("group", _key(points, tol_mm), lambda: symmetry_group(points, tol_mm), cache_dir)
    if G.ndim != 3 or G.shape[1:] != (3, 3):
        raise ValueError(f"symmetry cache holds an array of shape {G.shape}, expected (G,3,3); delete it")
    return G


def model_self_similarity(points: np.ndarray, cache_dir: str | Path | None = None) -> SelfSimilarity:
    """`pico_dist.geometry.symmetry.self_similarity` of points (N,3) mm (30° minimum), disk-cached."""

    def compute() -> np.ndarray:
        s = self_similarity(points)
        return np.concatenate([[s.residual_mm, s.angle_deg, s.min_angle_deg, s.floor_mm], s.axis, s.R.reshape(-1)])

    v = _cached_array("selfsim", _key(points, None), compute, cache_dir)
    return SelfSimilarity(float(v[0]), v[7:16].reshape(3, 3), v[4:7], float(v[1]), float(v[2]), float(v[3]))
