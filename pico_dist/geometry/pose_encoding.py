"""Crop-relative translation encoding (docs/design/geometry.md, PoseCNN-style, as in the paper).

A camera translation ``t_mm`` (3,) is encoded as
- ``xy`` (2,): the projection of the model origin (the joint origin), normalised to [0, 1] inside the crop
  box: ``ox = (u + 0.5 - x0) / (x1 - x0)`` (0 = the box's left edge, 1 = its right edge), same for oy;
- ``z``: depth in mm (paper). Optionally *scale-invariant*: ``z / s`` with ``s = sqrt(s_x s_y)`` the crop's
  resize ratio, so that the target matches what the network sees (the tool's apparent size in the crop).

Decoding inverts it: ``u = ox (x1 - x0) + x0 - 0.5`` and ``t = z K⁻¹ [u, v, 1]ᵀ``. All functions are
batched: t (...,3), K (...,3,3), box (...,4) = (x0, y0, x1, y1) pixel edges of the full image.

Rotation: the network's rotation is the camera rotation (*egocentric*, paper), or optionally *allocentric*: the
rotation relative to the viewing ray through the crop's centre, ``R_cam = R_crop R_net`` with ``R_crop`` the
smallest rotation taking the optical axis to that ray (`crop_rotation`). A crop-based network sees the same
picture of the tool at the same allocentric rotation wherever the crop lies in the image, whereas the camera
rotation of that picture changes with the ray (up to ~25° across a SurgRIPE frame).

`crop_decoding` gives the two per-crop factors (``z_to_mm``, ``R_crop``) for either option; `compose_pose` turns
the network's (R_net, xy, z) and the crop into the camera pose [R|t] (`decode_pose` computes the factors first).
`predicted_pose` is the one function from the network's *outputs* and a crop (`crop_frame`, or a `PICODataset`
batch, which carries the same keys) to the 3x4 camera pose: training, evaluation, export and inference all call it.
It takes the outputs of the PyTorch network (``R``) and of the exported ONNX graph, which has no SVD and gives the
raw 9 rotation values (``rot_raw``, projected here).
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
from torch import Tensor

from pico_dist.geometry.rotations import project_to_so3, rotation_6d_to_matrix

#: The network's unit of length (mm): its z and depth outputs are multiples of it (an untrained net starts near one
#: unit, a laparoscopic distance; `pico_dist.models.pico`), and the length loss terms (translation_z, points) are
#: measured in it (`pico_dist.losses.terms`).
LENGTH_UNIT_MM = 100.0

#: The keys of a crop (`crop_frame`; a `PICODataset` item has them too) that `predicted_pose` reads.
CROP_KEYS = ("K_full", "box", "z_to_mm", "R_crop")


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


def ray_rotation(ray: Tensor) -> Tensor:
    """The smallest rotation (...,3,3) taking the optical axis (0,0,1) to the direction of ray (...,3) (z > 0).

    Rodrigues' formula with axis ``e_z × d`` and ``cos = d_z``: ``I + [v]× + [v]×² / (1 + d_z)``.
    """
    d = ray / torch.linalg.norm(ray, dim=-1, keepdim=True)
    vx, vy, c = -d[..., 1], d[..., 0], d[..., 2]  # v = e_z × d = (-d_y, d_x, 0)
    zero = torch.zeros_like(c)
    V = torch.stack(
        [
            torch.stack([zero, zero, vy], -1),
            torch.stack([zero, zero, -vx], -1),
            torch.stack([-vy, vx, zero], -1),
        ],
        dim=-2,
    )
    eye = torch.eye(3, dtype=d.dtype, device=d.device).expand(V.shape)
    return eye + V + (V @ V) / (1.0 + c)[..., None, None]


def crop_rotation(K: Tensor, box: Tensor) -> Tensor:
    """``R_crop`` (...,3,3): `ray_rotation` of the viewing ray through the centre of crop ``box`` (...,4)."""
    centre = torch.stack([(box[..., 0] + box[..., 2]) / 2 - 0.5, (box[..., 1] + box[..., 3]) / 2 - 0.5], dim=-1)
    pixel = torch.cat([centre, torch.ones_like(centre[..., :1])], dim=-1)
    return ray_rotation((torch.linalg.inv(K) @ pixel.unsqueeze(-1)).squeeze(-1))


def crop_decoding(
    K: Tensor,
    box: Tensor,
    out_size: tuple[int, int] = (224, 224),
    scale_invariant_z: bool = False,
    allocentric: bool = False,
) -> tuple[Tensor, Tensor]:
    """The per-crop decoding factors: (``z_to_mm`` (...), the factor from the z target to camera z in mm — 1, or
    the resize ratio with scale-invariant z; ``R_crop`` (...,3,3), camera rotation = R_crop @ network rotation —
    the identity, or `crop_rotation` when allocentric)."""
    z_to_mm = crop_resize_ratio(box, out_size) if scale_invariant_z else torch.ones_like(box[..., 0])
    if allocentric:
        R_crop = crop_rotation(K, box)
    else:
        R_crop = torch.eye(3, dtype=box.dtype, device=box.device).expand(*box.shape[:-1], 3, 3)
    return z_to_mm, R_crop


def encode_pose(
    P: Tensor,
    K: Tensor,
    box: Tensor,
    out_size: tuple[int, int] = (224, 224),
    scale_invariant_z: bool = False,
    allocentric: bool = False,
) -> tuple[Tensor, Tensor, Tensor]:
    """Camera pose P (...,3,4) [R|t] -> the network's targets (R_net (...,3,3), xy (...,2), z (...)).

    ``R_net = R_cropᵀ R`` (R itself unless allocentric)."""
    xy, z = encode_translation(P[..., :, 3], K, box, out_size, scale_invariant_z)
    _, R_crop = crop_decoding(K, box, out_size, scale_invariant_z, allocentric)
    return R_crop.transpose(-1, -2) @ P[..., :, :3], xy, z


def compose_pose(
    R_net: Tensor, xy: Tensor, z: Tensor, K: Tensor, box: Tensor, z_to_mm: Tensor, R_crop: Tensor
) -> Tensor:
    """The network's outputs for a crop -> camera pose P (...,3,4) [R|t], t in mm, given the crop's decoding
    factors.

    R_net (...,3,3) the network's rotation, xy (...,2) the origin in the crop, z (...) the z target; K (...,3,3)
    of the full image, box (...,4) the crop; z_to_mm (...) and R_crop (...,3,3) from `crop_decoding` (a
    `PICODataset` batch carries both).
    """
    t = decode_translation(xy, z * z_to_mm, K, box)
    return torch.cat([R_crop @ R_net, t.unsqueeze(-1)], dim=-1)


def decode_pose(
    R_net: Tensor,
    xy: Tensor,
    z: Tensor,
    K: Tensor,
    box: Tensor,
    out_size: tuple[int, int] = (224, 224),
    scale_invariant_z: bool = False,
    allocentric: bool = False,
) -> Tensor:
    """Inverse of `encode_pose`: the network's (R_net, xy, z) for crop ``box`` -> camera pose P (...,3,4) mm."""
    z_to_mm, R_crop = crop_decoding(K, box, out_size, scale_invariant_z, allocentric)
    return compose_pose(R_net, xy, z, K, box, z_to_mm, R_crop)


def crop_frame(
    K: Tensor,
    box: Tensor,
    out_size: tuple[int, int] = (224, 224),
    scale_invariant_z: bool = False,
    allocentric: bool = False,
) -> dict[str, Tensor]:
    """What `predicted_pose` needs to know of a crop: ``K_full`` (...,3,3) of the full image, ``box`` (...,4), and its
    decoding factors ``z_to_mm`` (...) and ``R_crop`` (...,3,3) (`crop_decoding`) — the keys of a dataset item."""
    z_to_mm, R_crop = crop_decoding(K, box, out_size, scale_invariant_z, allocentric)
    return {"K_full": K, "box": box, "z_to_mm": z_to_mm, "R_crop": R_crop}


def network_rotation(out: Mapping[str, Tensor]) -> Tensor:
    """R_net (...,3,3) from the network's outputs: ``R`` when present (the PyTorch network; the 6D head's ONNX
    graph), else the raw values ``rot_raw`` projected to SO(3): (...,9) by SVD with det +1 (the 9D head's ONNX
    graph, as ONNX has no SVD), (...,6) by Gram-Schmidt."""
    if "R" in out:
        return out["R"]
    raw = out["rot_raw"]
    if raw.shape[-1] == 9:
        return project_to_so3(raw.reshape(*raw.shape[:-1], 3, 3))
    if raw.shape[-1] == 6:
        return rotation_6d_to_matrix(raw)
    raise ValueError(f"rot_raw must have 9 (9d head) or 6 (6d head) values, got shape {tuple(raw.shape)}")


def predicted_pose(out: Mapping[str, Tensor], crop: Mapping[str, Tensor]) -> Tensor:
    """Camera pose P_pred (...,3,4) [R|t], t in mm, from the network's outputs (``R`` or ``rot_raw``, ``xy`` (...,2),
    ``z`` (...)) for ``crop`` (`CROP_KEYS`: a `crop_frame`, or a dataset batch)."""
    return compose_pose(
        network_rotation(out), out["xy"], out["z"], crop["K_full"], crop["box"], crop["z_to_mm"], crop["R_crop"]
    )
