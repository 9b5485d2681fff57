"""Crop-relative translation encoding (DESIGN §5, PoseCNN-style, as in the paper).

A camera translation ``t_mm`` (3,) is encoded as
- ``xy`` (2,): the projection of the model origin (the joint origin), normalised to [0, 1] inside the crop
  box: ``ox = (u + 0.5 - x0) / (x1 - x0)`` (0 = the box's left edge, 1 = its right edge), same for oy;
- ``z``: depth in mm (paper). Optionally *scale-invariant*: ``z / s`` with ``s = sqrt(s_x s_y)`` the crop's
  resize ratio, so that the target matches what the network sees (the tool's apparent size in the crop).

Decoding inverts it: ``u = ox (x1 - x0) + x0 - 0.5`` and ``t = z K⁻¹ [u, v, 1]ᵀ``. All functions are
batched: t (...,3), K (...,3,3), box (...,4) = (x0, y0, x1, y1) pixel edges of the full image.
"""

from __future__ import annotations

import torch
from torch import Tensor


def crop_resize_ratio(box: Tensor, out_size: tuple[int, int]) -> Tensor:
    """Geometric-mean resize ratio ``sqrt(s_x s_y)`` (...) of crop ``box`` (...,4) resized to (W, H)."""
    W, H = out_size
    sx = W / (box[..., 2] - box[..., 0])
    sy = H / (box[..., 3] - box[..., 1])
    return torch.sqrt(sx * sy)


def encode_translation(
    t_mm: Tensor, K: Tensor, box: Tensor, out_size: tuple[int, int] = (224, 224), scale_invariant_z: bool = False
) -> tuple[Tensor, Tensor]:
    """Camera translation t_mm (...,3) -> (xy (...,2) normalised in the crop, z (...) mm or mm/ratio)."""
    x = (K @ t_mm.unsqueeze(-1)).squeeze(-1)
    uv = x[..., :2] / x[..., 2:3]
    lo, hi = box[..., :2], box[..., 2:]
    xy = (uv + 0.5 - lo) / (hi - lo)
    z = t_mm[..., 2]
    if scale_invariant_z:
        z = z / crop_resize_ratio(box, out_size)
    return xy, z


def decode_translation(
    xy: Tensor,
    z: Tensor,
    K: Tensor,
    box: Tensor,
    out_size: tuple[int, int] = (224, 224),
    scale_invariant_z: bool = False,
) -> Tensor:
    """Inverse of `encode_translation`: xy (...,2), z (...) -> t_mm (...,3)."""
    if scale_invariant_z:
        z = z * crop_resize_ratio(box, out_size)
    lo, hi = box[..., :2], box[..., 2:]
    uv = xy * (hi - lo) + lo - 0.5
    ones = torch.ones_like(uv[..., :1])
    ray = (torch.linalg.inv(K) @ torch.cat([uv, ones], dim=-1).unsqueeze(-1)).squeeze(-1)
    return ray * (z / ray[..., 2]).unsqueeze(-1)


def encode_pose(P: Tensor, K: Tensor, box: Tensor, **kw) -> tuple[Tensor, Tensor, Tensor]:
    """Camera pose P (...,3,4) [R|t] -> (R (...,3,3), xy (...,2), z (...))."""
    xy, z = encode_translation(P[..., :, 3], K, box, **kw)
    return P[..., :, :3], xy, z


def decode_pose(R: Tensor, xy: Tensor, z: Tensor, K: Tensor, box: Tensor, **kw) -> Tensor:
    """(R (...,3,3), xy (...,2), z (...)) -> camera pose P (...,3,4) [R|t], t in mm."""
    t = decode_translation(xy, z, K, box, **kw)
    return torch.cat([R, t.unsqueeze(-1)], dim=-1)
