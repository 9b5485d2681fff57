"""The preprocessed frame cache: what an item needs of a frame, decoded once, in memory-mappable arrays.

Decoding the 960x540 PNGs dominated the Dataset's time per sample (`benchmarks/data_pipeline.py` measures the
Dataset from the files against the cache: benchmarks/results/data_pipeline.json). A frame's *region* keeps only
what any crop of it can read:

- ``rgb`` (h,w,3) uint8: the frame inside the mask's tight box grown by a context (room for the margin, square
  crops, box jitter and roll), clipped to the frame;
- ``mask`` (bh,bw) bool inside the mask's tight box (the mask is empty elsewhere, by definition);
- ``depth`` (dh,dw) float32 mm inside the box of the non-zero pseudo-depth (zero elsewhere);
- the pose (3,4) and the mask's tight box (4,).

Crops are taken from a `FrameCanvas`, frame-sized buffers the region is pasted into, with the very OpenCV calls a
whole frame gets, so that a crop of the region equals the crop of the frame bit for bit (`covers` checks that a
crop reads only pasted pixels; a crop that needs more falls back to the frame's files).

On disk (`FrameCache`): one folder per frame, ``<dir>/<key[:2]>/<key>/`` holding ``region.bin`` (the three
arrays, C order, one after the other) and ``meta.json`` (their shapes and byte offsets, the origins, pose, tight
box), written atomically (a temporary folder renamed into place) and memory-mapped read-only, so that DataLoader
workers, ranks and all the trials of a sweep on a machine share one copy through the page cache. The
key hashes every input, as the pseudo-depth cache's does: the image, mask and pose files (path, size, modification
time), K, the crop margin, the context, and with depth the model points and pseudo-depth parameters.
Any changed input gives a new key; a stale entry is never read.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import mmap
import os
import shutil
import uuid
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pico_dist.data.crop import mask_bbox

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

CACHE_VERSION = 1


# ---------------------------------------------------------------------------------------------- regions


@dataclass(frozen=True)
class FrameRegion:
    """What the Dataset needs of one frame (module doc). Origins are (x, y) pixel indices of the patches' top-left
    pixels in the frame; ``frame_size`` (W, H); ``pose`` (3,4) [R|t] mm; ``tight_box`` (4,) float64 the mask's
    foreground box, pixel edges in the frame."""

    rgb: np.ndarray
    rgb_origin: tuple[int, int]
    mask: np.ndarray
    mask_origin: tuple[int, int]
    depth: np.ndarray
    depth_origin: tuple[int, int]
    frame_size: tuple[int, int]
    pose: np.ndarray
    tight_box: np.ndarray

    @property
    def rgb_bounds(self) -> tuple[int, int, int, int]:
        """(x0, y0, x1, y1) of the rgb patch in the frame (pixels x0 <= x < x1)."""
        (x, y), (h, w) = self.rgb_origin, self.rgb.shape[:2]
        return x, y, x + w, y + h

    @property
    def is_full_frame(self) -> bool:
        W, H = self.frame_size
        patches = ((self.rgb, self.rgb_origin), (self.mask, self.mask_origin), (self.depth, self.depth_origin))
        return all(tuple(origin) == (0, 0) and a.shape[:2] == (H, W) for a, origin in patches)


def context_bounds(
    tight: np.ndarray, margin_px: float, context: float, frame_size: tuple[int, int]
) -> tuple[int, int, int, int]:
    """Integer bounds (x0, y0, x1, y1) of the region kept around a tight mask box (4,): the square of half-side
    ``(1 + context)(D/2 + margin_px)`` about the box centre (D the box diagonal), clipped to the frame (W, H)."""
    x0, y0, x1, y1 = (float(v) for v in tight)
    half = (1.0 + context) * (math.hypot(x1 - x0, y1 - y0) / 2 + max(margin_px, 0.0))
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    W, H = frame_size
    return (
        max(0, math.floor(cx - half)),
        max(0, math.floor(cy - half)),
        min(W, math.ceil(cx + half)),
        min(H, math.ceil(cy + half)),
    )


def _nonzero_bounds(a: np.ndarray) -> tuple[int, int, int, int] | None:
    rows, cols = np.flatnonzero(a.any(axis=1)), np.flatnonzero(a.any(axis=0))
    if len(rows) == 0:
        return None
    return int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1


def _patch(a: np.ndarray, bounds: tuple[int, int, int, int] | None) -> tuple[np.ndarray, tuple[int, int]]:
    if bounds is None:
        return np.zeros((0, 0), a.dtype), (0, 0)
    x0, y0, x1, y1 = bounds
    return np.ascontiguousarray(a[y0:y1, x0:x1]), (x0, y0)


def region_from_frame(
    rgb: np.ndarray, mask: np.ndarray, depth_mm: np.ndarray, pose: np.ndarray, margin_px: float, context: float
) -> FrameRegion:
    """The region of a decoded frame: rgb (H,W,3) uint8, mask (H,W) bool (not empty), depth (H,W) float32 mm,
    pose (3,4)."""
    H, W = mask.shape
    tight = mask_bbox(mask)
    rgb_patch, rgb_origin = _patch(rgb, context_bounds(tight, margin_px, context, (W, H)))
    mask_patch, mask_origin = _patch(mask, _nonzero_bounds(mask))
    depth_patch, depth_origin = _patch(depth_mm.astype(np.float32, copy=False), _nonzero_bounds(depth_mm > 0))
    return FrameRegion(
        rgb_patch, rgb_origin, mask_patch, mask_origin, depth_patch, depth_origin, (W, H), pose, tight
    )  # fmt: skip


def full_frame_region(rgb: np.ndarray, mask: np.ndarray, depth_mm: np.ndarray, pose: np.ndarray) -> FrameRegion:
    """The whole frame as a region (a crop the cached region cannot serve; a box source that needs the frame)."""
    H, W = mask.shape
    depth = depth_mm.astype(np.float32, copy=False)
    tight = mask_bbox(mask) if mask.any() else np.zeros(4)
    return FrameRegion(rgb, (0, 0), mask, (0, 0), depth, (0, 0), (W, H), pose, tight)


def needed_bounds(M: np.ndarray, out_size: tuple[int, int], frame_size: tuple[int, int]) -> tuple[int, int, int, int]:
    """Frame pixels (x0, y0, x1, y1) that a warp by M (3,3, frame -> output pixel coordinates) into out_size (W, H)
    can read: the preimage of the output's pixel edges, one pixel more each side for bilinear neighbours, clipped."""
    W_out, H_out = out_size
    corners = np.array([[-0.5, -0.5, 1], [W_out - 0.5, -0.5, 1], [-0.5, H_out - 0.5, 1], [W_out - 0.5, H_out - 0.5, 1]])
    src = corners @ np.linalg.inv(M).T
    xy = src[:, :2] / src[:, 2:]
    W, H = frame_size
    return (
        max(0, math.floor(xy[:, 0].min()) - 1),
        max(0, math.floor(xy[:, 1].min()) - 1),
        min(W, math.floor(xy[:, 0].max()) + 2),
        min(H, math.floor(xy[:, 1].max()) + 2),
    )


def covers(region: FrameRegion, bounds: tuple[int, int, int, int]) -> bool:
    """Whether the region's rgb patch holds every frame pixel of ``bounds`` (x0, y0, x1, y1)."""
    rx0, ry0, rx1, ry1 = region.rgb_bounds
    x0, y0, x1, y1 = bounds
    return x0 >= x1 or y0 >= y1 or (rx0 <= x0 and ry0 <= y0 and x1 <= rx1 and y1 <= ry1)


class FrameCanvas:
    """Frame-sized buffers that a region is pasted into, so that a crop runs the same OpenCV call on the same
    pixels as for the whole frame. Outside the pasted patch the rgb buffer holds stale pixels (a crop must stay
    inside it: `covers`); the mask (uint8 0/1, what OpenCV warps) and depth buffers are zero there (cleared after
    each use). One per process."""

    def __init__(self) -> None:
        self._bufs: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # rgb, mask, depth

    def _buffers(self, frame_size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        W, H = frame_size
        if self._bufs is None or self._bufs[1].shape != (H, W):
            self._bufs = (np.zeros((H, W, 3), np.uint8), np.zeros((H, W), np.uint8), np.zeros((H, W), np.float32))
        return self._bufs

    @contextlib.contextmanager
    def paste(self, region: FrameRegion) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Yields (rgb (H,W,3) uint8, mask (H,W) uint8 0/1, depth (H,W) float32) frame-sized arrays holding the
        region's patches."""
        if region.is_full_frame:
            mask = region.mask.view(np.uint8) if region.mask.dtype == np.bool_ else region.mask
            yield region.rgb, mask, region.depth
            return
        rgb, mask, depth = self._buffers(region.frame_size)
        written = []
        for buf, patch, (x, y) in (
            (rgb, region.rgb, region.rgb_origin),
            (mask, region.mask, region.mask_origin),
            (depth, region.depth, region.depth_origin),
        ):
            h, w = patch.shape[:2]
            buf[y : y + h, x : x + w] = patch
            written.append((buf, (slice(y, y + h), slice(x, x + w))))
        try:
            yield rgb, mask, depth
        finally:
            for buf, where in written[1:]:  # mask and depth: back to all zeros
                buf[where] = 0


# ---------------------------------------------------------------------------------------------- the cache


def _file_identity(path: Path) -> str:
    st = os.stat(path)
    return f"{os.fspath(path)}|{st.st_size}|{st.st_mtime_ns}"


def frame_key(
    split_dir: str,
    files: tuple[Path, ...],
    K: np.ndarray,
    margin_px: float,
    context: float,
    depth_key: str | None,
) -> str:
    """sha256 of every input of a frame's region: the split's resolved folder, its files' identity (image, mask,
    pose: path, size, mtime), K (3,3), margin, context and ``depth_key`` (the model points' digest and pseudo-depth
    parameters; None without depth)."""
    h = hashlib.sha256()
    parts = (f"v{CACHE_VERSION}", split_dir, *map(_file_identity, files), f"{margin_px!r}|{context!r}", str(depth_key))
    for part in parts:
        h.update(part.encode() + b"\0")
    h.update(np.ascontiguousarray(K, dtype=np.float64).tobytes())
    return h.hexdigest()


def depth_key(points_digest: str, params: DataclassInstance) -> str:
    """The depth part of `frame_key`: model points (their digest) and the pseudo-depth parameters (a dataclass)."""
    return f"{points_digest}|{sorted(asdict(params).items())}"


_ARRAYS = (("rgb", np.uint8), ("mask", np.bool_), ("depth", np.float32))


def _map(path: Path) -> mmap.mmap | None:
    with open(path, "rb") as f:
        return mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) if os.fstat(f.fileno()).st_size else None


def _view(mapped: mmap.mmap | None, meta: dict, name: str, dtype: type) -> np.ndarray:
    """One cached array: a read-only view of the mapped file at its recorded offset and shape."""
    shape = tuple(meta[f"{name}_shape"])
    if not all(shape):
        return np.zeros(shape, dtype)
    if mapped is None:
        raise ValueError(f"{name}: the cached region's file is empty, its meta.json records shape {shape}")
    return np.frombuffer(mapped, dtype=dtype, count=math.prod(shape), offset=meta[f"{name}_offset"]).reshape(shape)


class FrameCache:
    """Regions on disk under ``directory`` (module doc); ``hits``/``misses`` count this process's look-ups."""

    def __init__(self, directory: str | Path):
        self.dir = Path(directory)
        self.hits = 0
        self.misses = 0

    def _path(self, key: str) -> Path:
        return self.dir / key[:2] / key

    def load(self, key: str) -> FrameRegion | None:
        """The cached region (memory-mapped, read-only), or None when absent (or damaged: then it is removed, to be
        written again)."""
        path = self._path(key)
        try:
            meta = json.loads((path / "meta.json").read_text())
            mapped = _map(path / "region.bin")
        except FileNotFoundError:
            self.misses += 1
            return None
        except (OSError, ValueError):  # a truncated or unreadable entry (a disk that filled up, a hand edit)
            shutil.rmtree(path, ignore_errors=True)
            self.misses += 1
            return None
        self.hits += 1
        rgb, mask, depth = (_view(mapped, meta, name, dtype) for name, dtype in _ARRAYS)
        return FrameRegion(
            rgb,
            tuple(meta["rgb_origin"]),
            mask,
            tuple(meta["mask_origin"]),
            depth,
            tuple(meta["depth_origin"]),
            tuple(meta["frame_size"]),
            np.array(meta["pose"], dtype=np.float64),
            np.array(meta["tight_box"], dtype=np.float64),
        )

    def save(self, key: str, region: FrameRegion) -> None:
        """Write atomically: a temporary folder beside the entry, renamed into place (a concurrent writer of the
        same key wrote the same arrays: the first rename wins and the other folder is dropped)."""
        path = self._path(key)
        if path.is_dir():
            return
        tmp = path.parent / f".{key}.{uuid.uuid4().hex}.tmp"
        tmp.mkdir(parents=True)
        try:
            meta = {
                "version": CACHE_VERSION,
                "frame_size": list(region.frame_size),
                "pose": region.pose.tolist(),  # floats round-trip exactly through JSON (repr)
                "tight_box": region.tight_box.tolist(),
            }
            with open(tmp / "region.bin", "wb") as f:
                for name, dtype in _ARRAYS:
                    a = np.ascontiguousarray(getattr(region, name), dtype=dtype)
                    meta[f"{name}_origin"] = list(getattr(region, f"{name}_origin"))
                    meta[f"{name}_shape"] = list(a.shape)
                    meta[f"{name}_offset"] = f.tell()
                    f.write(a.tobytes())
                    f.write(b"\0" * (-f.tell() % 64))  # aligned starts
            (tmp / "meta.json").write_text(json.dumps(meta))
            os.rename(tmp, path)
        except OSError:
            if not path.is_dir():
                raise
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
