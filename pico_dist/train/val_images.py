"""What the network does, as a picture: the first validation crops with the predicted and the true pose axes
(`pico_dist.reports.pose_grid`), drawn from the model as it is after an epoch (logged every
``tracking.pose_images_every`` epochs)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch
from torch.utils.data import default_collate

from pico_dist.data.imagenet import IMAGENET_MEAN, IMAGENET_STD
from pico_dist.geometry.pose_encoding import predicted_pose
from pico_dist.reports.pose_grid import pose_grid

if TYPE_CHECKING:
    from pico_dist.data.dataset import PICODataset
    from pico_dist.models import PICO

#: The key the grid is logged under (the run's Images tab).
POSE_IMAGES_KEY = "val/pose_axes"


def pose_images_due(every: int, epoch: int, epochs: int) -> bool:
    """Whether epoch ``epoch`` (0-based, of ``epochs``) draws the grid: every ``every`` epochs from the first, and
    the last; never when ``every`` is 0."""
    return every > 0 and (epoch % every == 0 or epoch == epochs - 1)


def denormalise_images(x: torch.Tensor) -> np.ndarray:
    """ImageNet-normalised images (B,3,S,S) float -> (B,S,S,3) uint8 RGB."""
    rgb = x.detach().float().cpu().permute(0, 2, 3, 1).numpy() * IMAGENET_STD + IMAGENET_MEAN
    return np.clip(np.rint(rgb * 255.0), 0, 255).astype(np.uint8)


@torch.no_grad()
def validation_pose_grid(
    model: PICO, dataset: PICODataset, count: int = 8, device: str | torch.device = "cpu", cols: int = 4
) -> np.ndarray:
    """The first ``count`` items of ``dataset`` (always the same frames) through ``model``'s pose
    path (eval mode; the caller's train/eval mode is restored), drawn by `pose_grid` with axes half the model's
    diameter long. Returns (H,W,3) uint8 RGB."""
    items = [dataset[i] for i in range(min(count, len(dataset)))]
    if not items:
        raise ValueError("validation_pose_grid: the validation set is empty")
    batch = default_collate(items)
    tensors = {k: v.to(device) for k, v in batch.items() if torch.is_tensor(v)}
    was_training = model.training
    model.eval()
    try:
        out = {k: v.float() for k, v in model.forward_pose(tensors["image"]).items()}
    finally:
        model.train(was_training)
    P_pred = predicted_pose(out, tensors).double().cpu().numpy()
    return pose_grid(
        denormalise_images(batch["image"]),
        P_pred,
        batch["pose"].double().numpy(),
        batch["K"].double().numpy(),
        0.5 * batch["diameter_mm"].double().numpy(),
        cols=cols,
    )
