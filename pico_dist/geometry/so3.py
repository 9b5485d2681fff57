"""Rotation validity in numpy: the one check that the data reader, the metrics and `is_rotation` share.

Torch-free on purpose, so that ``pico_dist.data.surgripe`` and ``pico_dist.metrics`` import without torch.

A matrix R (3,3) is a rotation when it is **orthonormal**, ``max_ij |(RᵀR − I)_ij| < atol``, and **proper**,
``det R > 0``. Orthonormality within ``atol`` already bounds ``|det R|`` to ``1 ± 4.5·atol`` (the eigenvalues of
RᵀR lie within ``3·atol`` of 1), so the determinant is checked for its sign only: it tells a rotation from a
reflection (det ≈ −1). Non-finite matrices are neither orthonormal nor proper.
"""

from __future__ import annotations

import numpy as np

#: Default tolerance on ``max|RᵀR − I|``: a float32 rotation saved to disk is orthonormal to ~1e-7.
ROTATION_ATOL = 1e-4


def orthonormality_error(R: np.ndarray) -> np.ndarray:
    """``max_ij |(RᵀR − I)_ij|`` of R (...,3,3) -> (...) float64 (NaN where R holds NaN)."""
    R = np.asarray(R, dtype=np.float64)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"rotation check expects (...,3,3), got {R.shape}")
    gram = np.swapaxes(R, -1, -2) @ R
    with np.errstate(invalid="ignore"):
        return np.abs(gram - np.eye(3)).max(axis=(-2, -1))


def rotation_flags(R: np.ndarray, atol: float = ROTATION_ATOL) -> tuple[np.ndarray, np.ndarray]:
    """(orthonormal, proper) bool arrays (...) for R (...,3,3): ``max|RᵀR − I| < atol`` and ``det R > 0``."""
    R = np.asarray(R, dtype=np.float64)
    err = orthonormality_error(R)
    finite = np.isfinite(R).all(axis=(-2, -1))
    det = np.linalg.det(np.where(finite[..., None, None], R, 0.0))
    return finite & (err < atol), finite & (det > 0)


def is_rotation_array(R: np.ndarray, atol: float = ROTATION_ATOL) -> np.ndarray:
    """True where R (...,3,3) is in SO(3) to within ``atol`` (orthonormal and proper) -> (...) bool."""
    orthonormal, proper = rotation_flags(R, atol)
    return orthonormal & proper


def rotation_problems(R: np.ndarray, atol: float = ROTATION_ATOL) -> list[str]:
    """What keeps one R (3,3) from being a rotation, one phrase each (empty when it is one)."""
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3):
        return [f"R has shape {R.shape}, expected (3, 3)"]
    if not np.isfinite(R).all():
        return ["R has non-finite values"]
    orthonormal, proper = rotation_flags(R, atol)
    problems = []
    if not orthonormal:
        problems.append(f"R is not orthonormal: max|RᵀR − I| = {float(orthonormality_error(R)):.3g} (>= {atol:g})")
    if not proper:
        problems.append(f"det R = {np.linalg.det(R):.6f}, expected +1 (a reflection is not a rotation)")
    return problems
