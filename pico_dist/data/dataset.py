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
import warnings
from pathlib import Path

import cv2
import numpy as np
import torch
from scipy.spatial.transform import Rotation
from torch.utils.data import Dataset

from pico_dist.data.augment import jitter_box, occlude, roll_homography
from pico_dist.data.config import AugmentConfig, DataConfig
from pico_dist.data.crop import (
    BoxSource,
    EmptyMaskError,
    box_with_margin,
    crop_resize,
    crop_rgb,
    mask_bbox,
)
from pico_dist.data.frame_cache import (
    FrameCache,
    FrameCanvas,
    FrameRegion,
    covers,
    depth_key,
    frame_key,
    full_frame_region,
    needed_bounds,
    region_from_frame,
)
from pico_dist.data.imagenet import IMAGENET_MEAN, IMAGENET_STD
from pico_dist.data.pseudo_depth import PseudoDepthCache, _digest
from pico_dist.data.surgripe import DataError, SurgRIPESplit
from pico_dist.geometry.camera import crop_affine, crop_K
from pico_dist.geometry.pose_encoding import crop_decoding, encode_translation, ray_rotation


def default_cache_dir() -> Path:
    """$PICO_CACHE_DIR, else ~/.cache/pico_dist (keys are content hashes, so one cache serves every root)."""
    return Path(os.environ.get("PICO_CACHE_DIR", Path.home() / ".cache" / "pico_dist")) / "pseudo_depth"


def train_val_split(n: int, val_fraction: float = 0.1, seed: int = 0) -> tuple[list[int], list[int]]:
    """Seeded split of range(n) into (train, val) indices, e.g. the paper's 90:10 split of TRAIN."""
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in [0, 1), got {val_fraction}")
    perm = np.random.default_rng(seed).permutation(n)
    n_val = int(round(n * val_fraction))
    if val_fraction > 0 and n >= 2:
        n_val = max(1, n_val)
    return sorted(perm[n_val:].tolist()), sorted(perm[:n_val].tolist())


#: (256,1,3) float32: ImageNet normalisation of each uint8 value per channel, (v / 255 - mean) / std in float32.
_NORMALISE_LUT = ((np.arange(256, dtype=np.float32)[:, None] / 255.0 - IMAGENET_MEAN) / IMAGENET_STD).reshape(256, 1, 3)


def normalise_image(rgb: np.ndarray) -> torch.Tensor:
    """uint8 (H,W,3) RGB -> float32 (3,H,W) ImageNet-normalised: ``(rgb / 255 - mean) / std`` in float32, by a
    look-up table (the same values, faster than the arithmetic)."""
    x = cv2.LUT(np.ascontiguousarray(rgb), _NORMALISE_LUT)
    return torch.from_numpy(np.ascontiguousarray(x.transpose(2, 0, 1)))


def uint8_image(rgb: np.ndarray) -> torch.Tensor:
    """uint8 (H,W,3) RGB -> uint8 (3,H,W), for `pico_dist.data.photometric.prepare_images` on the device."""
    return torch.from_numpy(np.ascontiguousarray(rgb.transpose(2, 0, 1)))


class PICODataset(Dataset):
    """Crops, targets and pseudo-depth for the frames ``indices`` of a SurgRIPE split.

    Frames are read through the frame cache (`pico_dist.data.frame_cache`; ``config.frame_cache``) when the box
    is the mask's (the default ``box_source``): items are the same bit for bit with the cache on or off. Roll is
    one warp of the crop (the roll composed with the crop's map), never of the frame. Photometric augmentation is
    not applied here: the training loop applies it to batches on the training device (`pico_dist.data.photometric`),
    where it also normalises the uint8 images of a training set built with ``normalise=False``.
    """

    def __init__(
        self,
        split: SurgRIPESplit,
        indices: list[int] | None = None,
        config: DataConfig = DataConfig(),
        cache_dir: str | Path | None = None,
        box_source: BoxSource | None = None,
        train: bool = False,
        with_depth: bool = True,
        normalise: bool = True,
    ):
        self.split = split
        self.normalise = normalise  # False: ``image`` is the uint8 crop (3,S,S); the loop normalises on the device
        self.indices = list(range(len(split))) if indices is None else list(indices)
        self.config = config
        cache_root = Path(cache_dir or default_cache_dir())
        self.cache = PseudoDepthCache(cache_root, config.pseudo_depth)
        self.augment = config.augment if train else AugmentConfig()
        if box_source is not None and self.augment.roll_deg > 0:
            raise ValueError("data.augment.roll_deg: roll needs the mask box (a custom box source sees whole frames)")
        self.box_source = box_source  # None: the mask box + margin (`pico_dist.data.crop.mask_box_source`)
        self.with_depth = with_depth  # False: no pseudo-depth (evaluation needs none); ``depth`` is all zeros
        pts = split.model_points
        m = min(config.n_model_points, len(pts))
        choice = np.random.default_rng(config.model_points_seed).choice(len(pts), m, replace=False)
        self._full_points = pts
        self.model_points = torch.from_numpy(pts[np.sort(choice)].astype(np.float32))
        self.diameter_mm = float(split.diameter_mm)
        use_cache = config.frame_cache.enabled and box_source is None
        self.frame_cache = FrameCache(cache_root / "frames") if use_cache else None
        self._split_dir = str(split.dir.resolve())
        self._depth_key = depth_key(_digest(pts), config.pseudo_depth) if with_depth else None
        self._canvas = FrameCanvas()
        self.fallbacks = 0  # crops that needed more of the frame than the cached region holds

    def __len__(self) -> int:
        return len(self.indices)

    def __getstate__(self) -> dict:  # DataLoader workers (spawn) get no buffers; each makes its own
        state = dict(self.__dict__)
        state["_canvas"] = FrameCanvas()
        return state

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

    # ------------------------------------------------------------------------------------ reading a frame

    def _decoded(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Frame i from its files: rgb (H,W,3) uint8, mask (H,W) bool (not empty), pseudo-depth (H,W) float32 mm,
        pose (3,4)."""
        s = self.split[i]
        if not s.mask.any():
            raise DataError(f"{self.split.frames[i].mask}: mask is empty")
        H, W = s.mask.shape
        if self.with_depth:
            depth = self.cache.get(self._full_points, s.pose, s.K, (W, H))
        else:
            depth = np.zeros((H, W), np.float32)
        return s.rgb, s.mask, depth, s.pose

    def _region(self, i: int) -> FrameRegion:
        """The frame's region (`pico_dist.data.frame_cache`): from the cache, else decoded (and cached)."""
        if self.box_source is not None:
            return full_frame_region(*self._decoded(i))
        c = self.config
        if self.frame_cache is None:
            return region_from_frame(*self._decoded(i), c.margin_px, c.frame_cache.context)
        f = self.split.frames[i]
        files, K = (f.image, f.mask, f.pose), self.split.K
        key = frame_key(self._split_dir, files, K, c.margin_px, c.frame_cache.context, self._depth_key)
        region = self.frame_cache.load(key)
        if region is None:
            region = region_from_frame(*self._decoded(i), c.margin_px, c.frame_cache.context)
            self.frame_cache.save(key, region)
        return region

    def _fallback(self, i: int) -> FrameRegion:
        self.fallbacks += 1
        if self.fallbacks == 1:
            warnings.warn(
                f"{self.split.frames[i].image}: this crop needs more of the frame than the cached region holds "
                f"(data.frame_cache.context={self.config.frame_cache.context}); reading the files instead (slower, "
                "same result): raise data.frame_cache.context for this augmentation",
                stacklevel=3,
            )
        return full_frame_region(*self._decoded(i))

    # ------------------------------------------------------------------------------------ one item

    def _box(self, i: int, region: FrameRegion, tight: np.ndarray) -> np.ndarray:
        """The crop box (4,): the mask's tight box + margin, or the custom box source's on the whole frame."""
        if self.box_source is None:
            return box_with_margin(tight, self.config.margin_px, self.config.square)
        with self._canvas.paste(region) as (rgb, mask, _):
            try:
                return np.asarray(self.box_source(rgb, mask.view(np.bool_)), dtype=np.float64)
            except EmptyMaskError as e:
                raise DataError(f"{self.split.frames[i].mask}: {e}") from e

    def __getitem__(self, item: int) -> dict:
        i = self.indices[item]
        region = self._region(i)
        aug = self.augment
        rng = self._rng() if aug.any else None  # None: no augmentation, torch's RNG left as it is
        roll, tight, pose = self._roll(region, rng)
        box = self._box(i, region, tight)
        if rng is not None and (aug.box_shift > 0 or aug.box_scale > 0):
            box = jitter_box(box, rng, aug.box_shift, aug.box_scale)
        rgb_c, mask_c, depth_c = self._crops(i, region, box, roll)
        if rng is not None:
            rgb_c, mask_c, depth_c = occlude(rgb_c, mask_c, depth_c, rng, aug)  # as it is unless drawn
        return {
            "image": normalise_image(rgb_c) if self.normalise else uint8_image(rgb_c),
            "mask": torch.from_numpy(mask_c.astype(np.float32))[None],
            "depth": torch.from_numpy(depth_c)[None],
            **self._pose_targets(pose, box),
            "model_points": self.model_points,
            "diameter_mm": torch.tensor(self.diameter_mm, dtype=torch.float32),
            "tool": self.split.tool,
            "name": self.split.frames[i].name,
        }

    def _roll(
        self, region: FrameRegion, rng: np.random.Generator | None
    ) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
        """(the roll's frame map H (3,3) or None, the tight mask box, the pose) of the frame, rolled by a drawn angle
        when ``augment.roll_deg`` asks, as it is when not or when the roll pushed the tool out of view."""
        roll_deg = self.augment.roll_deg
        if roll_deg > 0:
            assert rng is not None  # a roll is an augmentation: `__getitem__` drew a generator
            Rz, H = roll_homography(self.split.K, np.deg2rad(rng.uniform(-roll_deg, roll_deg)))
            rolled = rolled_mask_box(region, H)
            if rolled is not None:  # keep the frame as is if the roll pushed the tool out of view
                return H, rolled, Rz @ region.pose
        return None, region.tight_box, region.pose

    def _crops(
        self, i: int, region: FrameRegion, box: np.ndarray, roll: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rgb, mask, depth) crops (S,S) of ``box`` in frame ``i`` (after the ``roll`` map when rolled), from
        ``region`` when it covers what the crop needs, else from the whole frame."""
        S = self.config.image_size
        out = (S, S)
        M = crop_affine(box, out) if roll is None else crop_affine(box, out) @ roll  # frame -> crop pixels
        if not covers(region, needed_bounds(M, out, region.frame_size)):
            region = self._fallback(i)
        with self._canvas.paste(region) as (rgb, mask, depth):
            if roll is None:  # crop_mask and crop_depth without their frame-sized copies: the same values
                rgb_c = crop_rgb(rgb, box, out)
                mask_c = crop_resize(mask, box, out, cv2.INTER_NEAREST) > 0
                depth_c = crop_resize(depth, box, out, cv2.INTER_NEAREST)
            else:
                rgb_c, mask_c, depth_c = warp_crops(rgb, mask, depth, M, out)
                rgb_c, mask_c, depth_c = clip_to_frame(rgb_c, mask_c, depth_c, box, region.frame_size)
        return rgb_c, mask_c, depth_c

    def _pose_targets(self, pose: np.ndarray, box: np.ndarray) -> dict[str, torch.Tensor]:
        """The pose items of a crop ``box`` of a frame at ``pose``: the targets (``R``, ``xy``, ``z``), what decodes
        the network's outputs (``z_to_mm``, ``R_crop``, ``box``, ``K_full``), the crop's ``K`` and the ``pose``."""
        K, c = self.split.K, self.config
        out = (c.image_size, c.image_size)
        pose_t, K_t, box_t = torch.from_numpy(pose), torch.from_numpy(K), torch.from_numpy(box)
        xy, z = encode_translation(pose_t[:, 3], K_t, box_t, out, c.scale_invariant_z)
        z_to_mm, R_crop = crop_decoding(K_t, box_t, out, c.scale_invariant_z, c.allocentric)
        return {
            "R": pose_t[:, :3].float(),
            "xy": xy.float(),
            "z": z.float(),
            "z_to_mm": z_to_mm.float(),
            "R_crop": R_crop.float(),
            "K": torch.from_numpy(crop_K(K, box, out)).float(),
            "box": torch.from_numpy(box).float(),
            "pose": pose_t.float(),
            "K_full": torch.from_numpy(K).float(),
        }


def _translation(x: float, y: float) -> np.ndarray:
    return np.array([[1.0, 0.0, x], [0.0, 1.0, y], [0.0, 0.0, 1.0]])


def rolled_mask_box(region: FrameRegion, H: np.ndarray) -> np.ndarray | None:
    """Tight box (4,) of the mask after the frame is warped by H (3,3) (nearest, clipped to the frame, as a warp of
    the whole mask), or None when none of it stays in view. Only the window the mask can reach is warped."""
    x0, y0, x1, y1 = region.tight_box
    corners = np.array([[x0, y0, 1.0], [x1, y0, 1.0], [x0, y1, 1.0], [x1, y1, 1.0]]) @ H.T
    xy = corners[:, :2] / corners[:, 2:]
    W, Hf = region.frame_size
    wx0, wy0 = max(0, int(np.floor(xy[:, 0].min())) - 2), max(0, int(np.floor(xy[:, 1].min())) - 2)
    wx1, wy1 = min(W, int(np.ceil(xy[:, 0].max())) + 2), min(Hf, int(np.ceil(xy[:, 1].max())) + 2)
    if wx0 >= wx1 or wy0 >= wy1:
        return None
    M = _translation(-wx0, -wy0) @ H @ _translation(*region.mask_origin)  # affine: a roll's H is (K Rz K⁻¹)
    window = cv2.warpAffine(
        region.mask.astype(np.uint8), M[:2], (wx1 - wx0, wy1 - wy0), flags=cv2.INTER_NEAREST,
        borderMode=cv2.BORDER_CONSTANT, borderValue=0,
    )  # fmt: skip
    if not window.any():
        return None
    return mask_bbox(window) + np.array([wx0, wy0, wx0, wy0], dtype=np.float64)


def warp_crops(
    rgb: np.ndarray, mask: np.ndarray, depth_mm: np.ndarray, M: np.ndarray, out_size: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Crops through the frame -> crop map M (3,3) (a roll composed with the crop) of rgb (H,W,3) uint8, mask (H,W)
    bool or uint8 0/1, depth (H,W) float32 mm: rgb bilinear (S,S,3) uint8, mask nearest (S,S) bool, depth nearest
    (S,S) float32 mm; zero outside the frame. M is affine (last row 0 0 1, as a roll's K Rz K⁻¹ is) or projective."""
    affine = np.allclose(M[2], [0.0, 0.0, 1.0], rtol=0.0, atol=1e-12)

    def warp(a: np.ndarray, flags: int) -> np.ndarray:
        if affine:
            return cv2.warpAffine(a, M[:2], out_size, flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        return cv2.warpPerspective(a, M, out_size, flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=0)

    rgb_c = warp(rgb, cv2.INTER_LINEAR)
    mask_c = warp(mask if mask.dtype == np.uint8 else mask.astype(np.uint8), cv2.INTER_NEAREST) > 0
    depth_c = warp(depth_mm, cv2.INTER_NEAREST)
    return rgb_c, mask_c, depth_c


def frame_support(
    box: np.ndarray, out_size: tuple[int, int], frame_size: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """Which crop pixels of ``box`` (4,) lie on a frame of frame_size (W, H) — the rolled camera's sensor: (S,S)
    float32 the bilinear share of frame pixels (as a crop with zero padding blends them), (S,S) bool the nearest."""

    def axis(x0: float, x1: float, n_out: int, n: int) -> tuple[np.ndarray, np.ndarray]:
        u = np.arange(n_out, dtype=np.float64)
        x = (u + 0.5) * (x1 - x0) / n_out + x0 - 0.5  # the frame coordinate (pixel centres) of each crop pixel
        return np.clip(np.minimum(1.0 + x, n - x), 0.0, 1.0), (x >= -0.5) & (x < n - 0.5)

    (lx, nx), (ly, ny) = (
        axis(box[0], box[2], out_size[0], frame_size[0]),
        axis(box[1], box[3], out_size[1], frame_size[1]),
    )
    return np.outer(ly, lx).astype(np.float32), np.outer(ny, nx)


def clip_to_frame(
    rgb: np.ndarray, mask: np.ndarray, depth_mm: np.ndarray, box: np.ndarray, frame_size: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Crops of a rolled frame see nothing beyond its edges (a rolled camera's sensor is the same rectangle): zero
    (rgb: fade, as bilinear padding does) where ``box`` leaves the frame. Crops (S,S,3), (S,S), (S,S)."""
    W, H = frame_size
    if box[0] >= 0 and box[1] >= 0 and box[2] <= W and box[3] <= H:
        return rgb, mask, depth_mm
    share, inside = frame_support(box, (rgb.shape[1], rgb.shape[0]), frame_size)
    rgb = np.rint(rgb * share[..., None]).astype(np.uint8)
    return rgb, mask & inside, np.where(inside, depth_mm, 0.0).astype(np.float32)
