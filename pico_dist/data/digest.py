"""A short digest of a SurgRIPE split: what tells two runs on different data apart (MLflow's dataset inputs).

The digest covers what the targets and metrics are made of, without decoding an image: the frames' file names
(image/, mask/, pose/, in natural-sort order), every pose's values (float64, so re-saving the same pose as another
dtype of equal values keeps it), the camera matrix K and the model points of ``joint.npy``. Renaming, adding or
dropping a frame, or changing one pose, K or the model changes it; re-encoding an image does not.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from pico_dist.data.surgripe import FrameFiles, SurgRIPESplit

#: Hex characters kept (MLflow recommends at most 10 for a dataset digest).
DIGEST_LENGTH = 10


def _relative(path: Path | None, split_dir: Path) -> str:
    return "" if path is None else path.relative_to(split_dir).as_posix()


def frames_digest(
    frames: Sequence[FrameFiles], split_dir: Path, K: np.ndarray, model_points: np.ndarray | None = None
) -> str:
    """sha256 (first `DIGEST_LENGTH` hex characters) of the frames' relative file paths and pose values, K (3,3)
    and the model points (N,3) mm, in that order."""
    h = hashlib.sha256()
    for f in frames:
        h.update("\0".join(_relative(p, split_dir) for p in (f.image, f.mask, f.pose)).encode())
        if f.pose is not None:
            h.update(np.ascontiguousarray(np.load(f.pose, allow_pickle=False), dtype="<f8").tobytes())
    h.update(np.ascontiguousarray(K, dtype="<f8").tobytes())
    if model_points is not None:
        h.update(np.ascontiguousarray(model_points, dtype="<f8").tobytes())
    return h.hexdigest()[:DIGEST_LENGTH]


def split_digest(split: SurgRIPESplit, n_frames: int | None = None) -> str:
    """Digest of the first ``n_frames`` frames of ``split`` (all when None: what ``data.max_frames`` trains on)."""
    frames = split.frames if n_frames is None else split.frames[:n_frames]
    return frames_digest(frames, split.dir, split.K, split.model_points)
