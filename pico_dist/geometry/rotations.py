"""Rotations: SVD projection to SO(3), the 6D (Gram-Schmidt) representation, geodesic angle.

Convention: rotation matrices act on column vectors, ``x_cam = R @ x_model + t`` (OpenCV / SurgRIPE).
All functions are batched over leading dimensions and differentiable.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from pico_dist.geometry.so3 import ROTATION_ATOL, is_rotation_array


def project_to_so3(M: Tensor) -> Tensor:
    """Nearest rotation to ``M`` (...,3,3) in the Frobenius norm, with det +1 (special orthogonal Procrustes).

    ``R = U diag(1, 1, det(U Vᵀ)) Vᵀ`` where ``M = U S Vᵀ``. Returns R (...,3,3) in M's dtype (at least float32:
    the SVD and determinant run with autocast off, as bf16 has neither).
    """
    if M.shape[-2:] != (3, 3):
        raise ValueError(f"project_to_so3 expects (...,3,3), got {tuple(M.shape)}")
    with torch.autocast(device_type=M.device.type, enabled=False):
        M = M if M.dtype in (torch.float32, torch.float64) else M.float()
        U, _, Vh = torch.linalg.svd(M)
        det = torch.det(U @ Vh)
        ones = torch.ones_like(det)
        D = torch.diag_embed(torch.stack([ones, ones, det], dim=-1))
        return U @ D @ Vh


def rotation_6d_to_matrix(d6: Tensor) -> Tensor:
    """6D representation (...,6) -> R (...,3,3) by Gram-Schmidt (Zhou et al. 2019).

    The two 3-vectors are the first two *columns* of R.
    """
    if d6.shape[-1] != 6:
        raise ValueError(f"rotation_6d_to_matrix expects (...,6), got {tuple(d6.shape)}")
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = torch.nn.functional.normalize(a1, dim=-1)
    b2 = torch.nn.functional.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


def matrix_to_rotation_6d(R: Tensor) -> Tensor:
    """R (...,3,3) -> 6D representation (...,6): its first two columns."""
    return torch.cat([R[..., :, 0], R[..., :, 1]], dim=-1)


def geodesic_angle(R1: Tensor, R2: Tensor, eps: float = 1e-12) -> Tensor:
    """Angle of ``R1 R2ᵀ`` (...), radians in [0, π].

    Uses ``atan2(‖skew(R1 R2ᵀ)‖, tr(R1 R2ᵀ) - 1)`` rather than ``acos``: the same value, but with a
    finite gradient at 0 and near π (acos has an infinite derivative at ±1). ``eps`` keeps the norm's
    gradient finite at exactly zero rotation.
    """
    Rd = R1 @ R2.transpose(-1, -2)
    trace = Rd.diagonal(dim1=-2, dim2=-1).sum(-1)
    skew = torch.stack(
        [Rd[..., 2, 1] - Rd[..., 1, 2], Rd[..., 0, 2] - Rd[..., 2, 0], Rd[..., 1, 0] - Rd[..., 0, 1]], dim=-1
    )
    sin2 = torch.sqrt((skew * skew).sum(-1) + eps * eps)  # = 2 sin(angle) (+eps)
    return torch.atan2(sin2, trace - 1.0)


def is_rotation(R: Tensor, atol: float = ROTATION_ATOL) -> Tensor:
    """True where R (...,3,3) is in SO(3): ``max|RᵀR − I| < atol`` and ``det R > 0`` -> (...) bool, on R's device.

    The check itself is `pico_dist.geometry.so3.is_rotation_array` (numpy, float64), shared with the data reader
    and the metrics; this wrapper moves R to the CPU for it (a test/validation helper, not for the training step).
    """
    mask = is_rotation_array(R.detach().to("cpu", torch.float64).numpy(), atol)
    return torch.from_numpy(np.asarray(mask, dtype=bool)).to(R.device)
