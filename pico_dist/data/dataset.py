"""The torch Dataset: one SurgRIPE frame -> a dict of tensors for PICO.

Per item: ``image`` (3,S,S) ImageNet-normalised crop, ``mask`` (1,S,S) {0,1}, ``depth`` (1,S,S) pseudo-depth mm
(0 = no depth), ``R`` (3,3) camera rotation, ``xy`` (2,) joint origin in the crop [0,1], ``z`` () mm (or mm /
resize ratio with scale-invariant z), ``K`` (3,3) of the crop, ``box`` (4,) crop box in the full image (pixel
edges), ``z_to_mm`` () the factor from the z target to camera z in mm (1, or the resize ratio), ``R_crop`` (3,3)
the rotation from the network's rotation to the camera's (the identity, or the crop's ray rotation when
allocentric), ``pose`` (3,4) full-image ground truth, ``K_full`` (3,3), ``model_points`` (M,3) mm (a fixed
sample), ``diameter_mm`` (), ``tool`` str, ``name`` str.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation
from torch.utils.data import Dataset

from pico_dist.data.augment import AugmentConfig, jitter_box, photometric, roll_about_optical_axis
from pico_dist.data.crop import BoxSource, CropConfig, EmptyMaskError, crop_depth, crop_mask, crop_rgb
from pico_dist.data.pseudo_depth import PseudoDepthCache, PseudoDepthConfig
from pico_dist.data.surgripe import DataError, SurgRIPESplit
from pico_dist.geometry.camera import crop_K
from pico_dist.geometry.pose_encoding import crop_decoding, encode_translation, ray_rotation

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)


def default_cache_dir() -> Path:
    """$PICO_CACHE_DIR, else ~/.cache/pico_dist (keys are content hashes, so one cache serves every root)."""
    return Path(os.environ.get("PICO_CACHE_DIR", Path.home() / ".cache" / "pico_dist")) / "pseudo_depth"


@dataclass(frozen=True)
class DataConfig(CropConfig):
    """The config section ``data``: which frames (root, tool, split, validation share, frame cap), how an item is
    built (the crop fields of `CropConfig`, ``augment``, ``pseudo_depth``, the model-point sample) and how it is
    loaded (workers, pseudo-depth cache). `PICODataset` reads the item-building fields; the rest is the loop's."""

    root: str = "data/demo"  # a SurgRIPE-layout root
    tool: str = "LND"
    train_split: str = "TRAIN"
    val_fraction: float = 0.1  # the paper's 90:10 split of TRAIN
    split_seed: int = 0
    max_frames: int | None = None  # use only the first N TRAIN frames (smoke tests)
    n_model_points: int = 1024  # the fixed sample of model points per item (ADD, points and projection terms)
    model_points_seed: int = 0
    num_workers: int = 2
    cache_dir: str | None = None  # pseudo-depth cache; default $PICO_CACHE_DIR or ~/.cache/pico_dist
    augment: AugmentConfig = field(default_factory=AugmentConfig)  # training only
    pseudo_depth: PseudoDepthConfig = field(default_factory=PseudoDepthConfig)


def train_val_split(n: int, val_fraction: float = 0.1, seed: int = 0) -> tuple[list[int], list[int]]:
    """Seeded split of range(n) into (train, val) indices, e.g. the paper's 90:10 split of TRAIN."""
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in [0, 1), got {val_fraction}")
    perm = np.random.default_rng(seed).permutation(n)
    n_val = int(round(n * val_fraction))
    if val_fraction > 0 and n >= 2:
        n_val = max(1, n_val)
    return sorted(perm[n_val:].tolist()), sorted(perm[:n_val].tolist())


def normalise_image(rgb: np.ndarray) -> torch.Tensor:
    """uint8 (H,W,3) RGB -> float32 (3,H,W) ImageNet-normalised."""
    x = (rgb.astype(np.float32) / 255.0 - IMAGENET_MEAN) / IMAGENET_STD
    return torch.from_numpy(np.ascontiguousarray(x.transpose(2, 0, 1)))


class PICODataset(Dataset):
    """Crops, targets and pseudo-depth for the frames ``indices`` of a SurgRIPE split."""

    def __init__(
        self,
        split: SurgRIPESplit,
        indices: list[int] | None = None,
        config: DataConfig = DataConfig(),
        cache_dir: str | Path | None = None,
        box_source: BoxSource | None = None,
        train: bool = False,
        with_depth: bool = True,
    ):
        self.split = split
        self.indices = list(range(len(split))) if indices is None else list(indices)
        self.config = config
        self.cache = PseudoDepthCache(cache_dir or default_cache_dir(), config.pseudo_depth)
        self.box_source = box_source or config.mask_box_source()
        self.augment = config.augment if train else AugmentConfig()
        self.with_depth = with_depth  # False: no pseudo-depth (evaluation needs none); ``depth`` is all zeros
        pts = split.model_points
        m = min(config.n_model_points, len(pts))
        choice = np.random.default_rng(config.model_points_seed).choice(len(pts), m, replace=False)
        self._full_points = pts
        self.model_points = torch.from_numpy(pts[np.sort(choice)].astype(np.float32))
        self.diameter_mm = float(split.diameter_mm)

    def __len__(self) -> int:
        return len(self.indices)

    def mean_rotation_target(self) -> np.ndarray:
        """(3,3) mean (`scipy` chordal mean) of the rotation targets of this dataset's frames, read from the pose
        files only: the camera rotation, or with allocentric crops the rotation relative to the ray through the
        joint origin (which the crop centre's ray approximates). Used to initialise the rotation head."""
        R = np.stack([self.split.pose(i)[:, :3] for i in self.indices])
        if self.config.allocentric:
            t = torch.from_numpy(np.stack([self.split.pose(i)[:, 3] for i in self.indices]))
            R = ray_rotation(t).transpose(-1, -2).numpy() @ R
        return Rotation.from_matrix(R).mean().as_matrix()

    def _rng(self) -> np.random.Generator:
        # Drawn from torch's RNG, which DataLoader seeds per worker and per epoch.
        return np.random.default_rng(int(torch.randint(0, 2**31 - 1, ()).item()))

    def __getitem__(self, item: int) -> dict:
        i = self.indices[item]
        s = self.split[i]
        frame = self.split.frames[i]
        if not s.mask.any():
            raise DataError(f"{frame.mask}: mask is empty")
        H, W = s.mask.shape
        if self.with_depth:
            depth_full = self.cache.get(self._full_points, s.pose, s.K, (W, H))
        else:
            depth_full = np.zeros((H, W), np.float32)
        rgb, mask, pose = s.rgb, s.mask, s.pose
        aug = self.augment
        rng = self._rng() if aug.any else None
        if aug.roll_deg > 0:
            angle = np.deg2rad(rng.uniform(-aug.roll_deg, aug.roll_deg))
            rolled = roll_about_optical_axis(rgb, mask, depth_full, pose, s.K, angle)
            if rolled[1].any():  # keep the frame as is if the roll pushed the tool out of view
                rgb, mask, depth_full, pose = rolled
        try:
            box = np.asarray(self.box_source(rgb, mask), dtype=np.float64)
        except EmptyMaskError as e:
            raise DataError(f"{frame.mask}: {e}") from e
        if aug.box_shift > 0 or aug.box_scale > 0:
            box = jitter_box(box, rng, aug.box_shift, aug.box_scale)
        S = self.config.image_size
        out = (S, S)
        rgb_c = crop_rgb(rgb, box, out)
        if aug.photometric:
            rgb_c = photometric(rgb_c, aug, rng)
        K_crop = crop_K(s.K, box, out)
        pose_t, K_t, box_t = torch.from_numpy(pose), torch.from_numpy(s.K), torch.from_numpy(box)
        c = self.config
        xy, z = encode_translation(pose_t[:, 3], K_t, box_t, out, c.scale_invariant_z)
        z_to_mm, R_crop = crop_decoding(K_t, box_t, out, c.scale_invariant_z, c.allocentric)
        return {
            "image": normalise_image(rgb_c),
            "mask": torch.from_numpy(crop_mask(mask, box, out).astype(np.float32))[None],
            "depth": torch.from_numpy(crop_depth(depth_full, box, out))[None],
            "R": pose_t[:, :3].float(),
            "xy": xy.float(),
            "z": z.float(),
            "z_to_mm": z_to_mm.float(),
            "R_crop": R_crop.float(),
            "K": torch.from_numpy(K_crop).float(),
            "box": torch.from_numpy(box).float(),
            "pose": pose_t.float(),
            "K_full": torch.from_numpy(s.K).float(),
            "model_points": self.model_points,
            "diameter_mm": torch.tensor(self.diameter_mm, dtype=torch.float32),
            "tool": self.split.tool,
            "name": s.name,
        }
