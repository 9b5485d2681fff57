"""The seven loss terms of PICO (paper, Loss Functions), one plain function each.

Every term takes the network output ``out`` and a batch from `PICODataset` and returns the per-sample loss (B,);
`compute_losses` averages it (so that validation can gather per-sample values across ranks exactly).
Units are chosen so that no term dominates at initialisation (docs/design/losses.md; `benchmarks/step_cost.py`
records every term for an untrained network: ``initial_loss_terms`` in benchmarks/results/step_cost.json):
- seg, projection: Dice (dimensionless, [0,1]);
- depth: the scale-invariant log loss (dimensionless);
- rotation: geodesic angle in radians;
- translation_xy: squared distance of the crop-relative joint origin in half-crop units (2·Δxy);
- translation_z and points: lengths in units of ``LENGTH_UNIT_MM`` (100 mm).
"""

from __future__ import annotations

import cv2
import numpy as np
import shapely
import torch
import torch.nn.functional as F
from torch import Tensor

from pico_dist.geometry.camera import project, transform_points
from pico_dist.geometry.pose_encoding import LENGTH_UNIT_MM, predicted_pose  # the one decoding: outputs + crop -> [R|t]
from pico_dist.geometry.rotations import geodesic_angle

Batch = dict
Output = dict[str, Tensor]


def dice_loss(prob: Tensor, target: Tensor, smooth: float = 1.0) -> Tensor:
    """1 − Dice per sample (B,): prob, target (B,1,H,W) in [0,1]. ``smooth`` keeps empty masks finite."""
    dims = tuple(range(1, prob.ndim))
    inter = (prob * target).sum(dims)
    return 1.0 - (2.0 * inter + smooth) / (prob.sum(dims) + target.sum(dims) + smooth)


def image_size(batch: Batch) -> int:
    return int(batch["image"].shape[-1])


def predicted_points_px(out: Output, batch: Batch, n_points: int | None = None) -> Tensor:
    """Model points under the predicted pose, projected with the crop K: (B,M,2) crop px."""
    pts = batch["model_points"]
    if n_points is not None and n_points < pts.shape[1]:
        step = pts.shape[1] // n_points
        pts = pts[:, ::step][:, :n_points]
    P = predicted_pose(out, batch)
    return project(transform_points(P[..., :3], P[..., 3], pts), batch["K"])


def loss_seg(out: Output, batch: Batch) -> Tensor:
    """Dice between the predicted segmentation and the ground-truth mask."""
    return dice_loss(torch.sigmoid(out["seg_logits"]), batch["mask"])


def loss_depth(out: Output, batch: Batch, si_lambda: float = 1.0, min_depth_mm: float = 1.0) -> Tensor:
    """Scale-invariant log loss (Eigen et al.) on pixels with pseudo-depth: ``mean d² − λ (mean d)²``.

    ``λ = 1`` is the paper's equation. Predictions are clamped to ``min_depth_mm`` before the log; a sample
    without valid pixels has loss 0.
    """
    pred, gt = out["depth"], batch["depth"]
    valid = (gt > 0).float()
    d = (torch.log(pred.clamp_min(min_depth_mm)) - torch.log(gt.clamp_min(min_depth_mm))) * valid
    n = valid.sum(dim=(1, 2, 3)).clamp_min(1.0)
    return (d * d).sum(dim=(1, 2, 3)) / n - si_lambda * (d.sum(dim=(1, 2, 3)) / n) ** 2


def hull_mask(uv_px: np.ndarray, size: int, kind: str = "concave", ratio: float = 0.3) -> np.ndarray:
    """Binary (size,size) mask of the hull of image points uv_px (M,2) crop px (pixel centres at integers)."""
    ok = np.all(np.isfinite(uv_px), axis=1)
    uv = uv_px[ok]
    mask = np.zeros((size, size), np.uint8)
    if len(uv) < 3:
        return mask
    if kind == "concave":
        poly = shapely.concave_hull(shapely.MultiPoint(uv), ratio=ratio)
        if not isinstance(poly, shapely.Polygon):
            poly = poly.convex_hull
        if not isinstance(poly, shapely.Polygon):
            return mask
        ring = np.asarray(poly.exterior.coords)
    elif kind == "convex":
        ring = cv2.convexHull(uv.astype(np.float32))[:, 0]
    else:
        raise ValueError(f"hull kind must be 'concave' or 'convex', got {kind!r}")
    shift = 4  # sub-pixel vertex precision for fillPoly
    pts = np.clip(np.rint(ring * (1 << shift)), -(2**24), 2**24).astype(np.int32)
    cv2.fillPoly(mask, [pts], 1, lineType=cv2.LINE_8, shift=shift)
    return mask


def loss_projection(
    out: Output, batch: Batch, hull: str = "concave", hull_ratio: float = 0.3, hull_points: int = 256
) -> Tensor:
    """The paper's projection loss: model points under the predicted pose, projected with the crop K,
    downsampled, hull -> binary mask, Dice with the predicted segmentation. No gradient reaches the pose."""
    S = image_size(batch)
    with torch.no_grad():
        uv = predicted_points_px(out, batch, hull_points).detach().double().cpu().numpy()
    masks = np.stack([hull_mask(u, S, hull, hull_ratio) for u in uv])[:, None]
    target = torch.from_numpy(masks).to(out["seg_logits"].device, out["seg_logits"].dtype)
    return dice_loss(torch.sigmoid(out["seg_logits"]), target)


def soft_silhouette(uv_px: Tensor, size: int, downsample: int = 4, sigma_px: float = 1.0, gain: float = 2.0) -> Tensor:
    """Differentiable silhouette (B,1,G,G), G = size/downsample, of points uv_px (B,M,2) crop px.

    Each point is a Gaussian splat of ``sigma_px`` grid pixels; occupancy = 1 − exp(−gain · Σ splats).
    """
    G = size // downsample
    uv_g = (uv_px + 0.5) / downsample - 0.5
    grid = torch.arange(G, device=uv_px.device, dtype=uv_px.dtype)
    dx2 = (grid.view(1, 1, G) - uv_g[..., 0:1]) ** 2  # (B,M,G)
    dy2 = (grid.view(1, 1, G) - uv_g[..., 1:2]) ** 2
    gx, gy = torch.exp(-dx2 / (2 * sigma_px**2)), torch.exp(-dy2 / (2 * sigma_px**2))
    density = torch.einsum("bmy,bmx->byx", gy, gx)  # separable Gaussian: Σ_m gy_m(y) gx_m(x)
    return (1.0 - torch.exp(-gain * density)).unsqueeze(1)


def loss_projection_soft(
    out: Output, batch: Batch, soft_points: int = 512, soft_grid_px: int = 56, soft_sigma_px: float = 1.0
) -> Tensor:
    """Differentiable projection loss: Dice between the soft silhouette of the model under the predicted pose
    and the predicted segmentation (pooled to the silhouette's grid). The gradient reaches R, xy and z.

    The silhouette is rendered on a grid of about ``soft_grid_px`` pixels a side (the crop pooled by
    ``S // soft_grid_px``), with splats of ``soft_sigma_px`` grid pixels.
    """
    S = image_size(batch)
    factor = max(1, S // soft_grid_px)
    uv = predicted_points_px(out, batch, soft_points)
    sil = soft_silhouette(uv, S, factor, soft_sigma_px)
    seg = F.avg_pool2d(torch.sigmoid(out["seg_logits"]), factor)
    return dice_loss(seg, sil)


def loss_points(out: Output, batch: Batch) -> Tensor:
    """RMSE between model points under the predicted and the ground-truth pose, in LENGTH_UNIT_MM."""
    pts = batch["model_points"]
    P = predicted_pose(out, batch)
    pred = transform_points(P[..., :3], P[..., 3], pts)
    gt = transform_points(batch["R"], batch["pose"][:, :, 3], pts)
    rmse = torch.sqrt(((pred - gt) ** 2).sum(-1).mean(-1) + 1e-12)
    return rmse / LENGTH_UNIT_MM


def loss_rotation(out: Output, batch: Batch) -> Tensor:
    """Geodesic distance between predicted and ground-truth camera rotation, radians (finite gradient at 0 and π)."""
    return geodesic_angle(batch["R_crop"] @ out["R"], batch["R"])


def loss_translation_xy(out: Output, batch: Batch) -> Tensor:
    """MSE of the crop-relative joint origin, in half-crop units."""
    return ((2.0 * (out["xy"] - batch["xy"])) ** 2).sum(-1)


def loss_translation_z(out: Output, batch: Batch) -> Tensor:
    """MSE of z, in LENGTH_UNIT_MM."""
    return ((out["z"] - batch["z"]) / LENGTH_UNIT_MM) ** 2
