"""Pseudo-depth maps as the paper's methods section builds them, computed once per sample and cached.

Paper: sample model points, transform them by the ground-truth pose, project them with K to the nearest
pixel keeping the minimum depth where several land on one pixel, then replace zero-valued pixels by the
average of their non-zero neighbours. Hole filling is confined to the splat's closed support so that
the map does not grow into the background.
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict
from pathlib import Path

import cv2
import numpy as np

from pico_dist.data.config import PseudoDepthConfig
from pico_dist.io import atomic_write

CACHE_VERSION = 1


def splat_min_depth(points_cam: np.ndarray, K: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """Project camera points (N,3) mm with K to the nearest pixel, keep the minimum z: (H,W) float32 mm, 0 = none."""
    W, H = image_size
    z = points_cam[:, 2]
    front = z > 1e-6
    p = points_cam[front] @ K.T
    u = np.rint(p[:, 0] / p[:, 2]).astype(np.int64)
    v = np.rint(p[:, 1] / p[:, 2]).astype(np.int64)
    inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
    flat = np.full(H * W, np.inf)
    np.minimum.at(flat, v[inside] * W + u[inside], z[front][inside])
    flat[np.isinf(flat)] = 0.0
    return flat.reshape(H, W).astype(np.float32)


def fill_holes(depth_mm: np.ndarray, iterations: int, support_kernel_px: int) -> np.ndarray:
    """Replace zero pixels inside the closed support of depth_mm (H,W) by the mean of non-zero 3x3 neighbours."""
    valid = (depth_mm > 0).astype(np.uint8)
    k = max(1, support_kernel_px)
    support = cv2.morphologyEx(valid, cv2.MORPH_CLOSE, np.ones((k, k), np.uint8)).astype(bool)
    out = depth_mm.astype(np.float32).copy()
    box = np.ones((3, 3), np.float32)
    for _ in range(iterations):
        holes = support & (out <= 0)
        if not holes.any():
            break
        have = (out > 0).astype(np.float32)
        total = cv2.filter2D(out, -1, box, borderType=cv2.BORDER_CONSTANT)
        count = cv2.filter2D(have, -1, box, borderType=cv2.BORDER_CONSTANT)
        fill = holes & (count > 0)
        out[fill] = total[fill] / count[fill]
    return out


def pseudo_depth(
    model_points: np.ndarray,
    pose: np.ndarray,
    K: np.ndarray,
    image_size: tuple[int, int],
    params: PseudoDepthConfig = PseudoDepthConfig(),
) -> np.ndarray:
    """Pseudo-depth (H,W) float32 mm (0 = background) of model_points (N,3) mm under pose (3,4) with K (3,3)."""
    pts = model_points
    if params.n_points is not None and params.n_points < len(pts):
        idx = np.random.default_rng(params.seed).choice(len(pts), params.n_points, replace=False)
        pts = pts[idx]
    cam = pts @ pose[:, :3].T + pose[:, 3]
    sparse = splat_min_depth(cam, np.asarray(K, np.float64), image_size)
    return fill_holes(sparse, params.fill_iterations, params.support_kernel_px)


def _digest(*arrays: np.ndarray, extra: str = "") -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a, dtype=np.float64)
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    h.update(extra.encode())
    return h.hexdigest()


class PseudoDepthCache:
    """On-disk cache of pseudo-depth maps, keyed by every input (points, pose, K, size, params, version).

    A changed pose, model, K, image size or parameter gives a new key, so a stale file is never reused.
    Writes are atomic (temp file + rename), safe with many DataLoader workers and ranks.
    """

    def __init__(self, directory: str | Path, params: PseudoDepthConfig = PseudoDepthConfig()):
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.params = params
        self._model_digests: dict[int, str] = {}
        self.hits = 0
        self.misses = 0

    def key(self, model_points: np.ndarray, pose: np.ndarray, K: np.ndarray, image_size: tuple[int, int]) -> str:
        mid = id(model_points)
        if mid not in self._model_digests:  # hashing 30k points each call would dominate a warm load
            self._model_digests[mid] = _digest(model_points)
        extra = f"{self._model_digests[mid]}|{image_size}|{sorted(asdict(self.params).items())}|v{CACHE_VERSION}"
        return _digest(pose, K, extra=extra)

    def get(self, model_points: np.ndarray, pose: np.ndarray, K: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
        path = self.dir / f"{self.key(model_points, pose, K, image_size)}.npy"
        if path.is_file():
            self.hits += 1
            return np.load(path)
        self.misses += 1
        depth = pseudo_depth(model_points, pose, K, image_size, self.params)
        atomic_write(path, lambda f: np.save(f, depth))
        return depth
