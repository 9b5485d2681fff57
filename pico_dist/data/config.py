"""The config section ``data`` and its subsections, as the code takes them: `DataConfig` (with the crop fields of
`CropConfig`), ``data.augment`` (`AugmentConfig`), ``data.pseudo_depth`` (`PseudoDepthConfig`), ``data.frame_cache``
(`FrameCacheConfig`).

Plain dataclasses that check their own fields: nothing here imports torch, OpenCV or numpy, so that a job config
(`pico_dist.train.config`) loads, and a bad one fails, without the training stack.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pico_dist.choices import FieldValueError


@dataclass(frozen=True)
class CropConfig:
    """How a frame becomes the network's input; its fields sit directly in the config's ``data`` section
    (`DataConfig` extends it). image_size: side S of the network input px; margin_px: added
    to each side of the mask box; square: square crops (off in the paper); scale_invariant_z: z target divided by
    the resize ratio; allocentric: the rotation target is relative to the viewing ray through the crop centre (off in
    the paper: the camera rotation), see `pico_dist.geometry.pose_encoding`."""

    image_size: int = 224
    """Side S of the square network input, px; a multiple of 32 (the encoder's stride). The paper: 224."""
    margin_px: float = 30.0
    """Added to each side of the crop box, px (frame pixels), before the resize to image_size."""
    square: bool = False
    """Square the box about its centre before cropping (off in the paper: the box's aspect is kept and the crop
    stretched)."""
    scale_invariant_z: bool = False
    """Divide the z target by the crop's resize ratio, so that it does not depend on the box size (off in the
    paper)."""
    allocentric: bool = False
    """Rotation target relative to the viewing ray through the crop centre (off in the paper: the camera-frame
    rotation); see `pico_dist.geometry.pose_encoding`."""


@dataclass(frozen=True)
class AugmentConfig:
    """The config section ``data.augment`` (training only). All off by default (the paper trains without
    augmentation); the colour-jitter, noise and blur settings apply when ``photometric`` is on."""

    photometric: bool = False
    """Colour jitter, noise and blur on training crops (the settings below)."""
    brightness: float = 0.3
    """Colour jitter: max relative change of brightness."""
    contrast: float = 0.3
    """Colour jitter: max relative change of contrast."""
    saturation: float = 0.3
    """Colour jitter: max relative change of saturation."""
    hue: float = 0.03
    """Colour jitter: max shift of hue, as a fraction of the hue circle."""
    noise_std: float = 0.02
    """Gaussian pixel noise, standard deviation as a fraction of the 0..255 range."""
    blur_probability: float = 0.2
    """Chance that a crop is blurred."""
    box_shift: float = 0.0
    """Max shift of the crop box, as a fraction of its size (a detector's box error)."""
    box_scale: float = 0.0
    """Max relative change of the crop box's size."""
    roll_deg: float = 0.0
    """Max roll of the camera about its optical axis, degrees (the pose target turns with it)."""
    occlusion_probability: float = 0.0
    """Chance that a training crop gets a synthetic occluder (`occlude`), in [0, 1]."""
    occlusion_min: float = 0.2
    """Least share of the instrument's crop pixels an occluder hides."""
    occlusion_max: float = 0.6
    """Largest share it hides (the share is uniform in [min, max]); below 1."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.occlusion_probability <= 1.0:
            raise FieldValueError("occlusion_probability", f"{self.occlusion_probability} is not in [0, 1]")
        if not 0.0 < self.occlusion_min <= self.occlusion_max < 1.0:
            raise FieldValueError(
                "occlusion_min/max", f"need 0 < min <= max < 1, got {self.occlusion_min}, {self.occlusion_max}"
            )

    @property
    def any(self) -> bool:
        return (
            self.photometric
            or self.box_shift > 0
            or self.box_scale > 0
            or self.roll_deg > 0
            or self.occlusion_probability > 0
        )


@dataclass(frozen=True)
class PseudoDepthConfig:
    """The config section ``data.pseudo_depth``. n_points: model points sampled per map (None = all);
    fill_iterations: neighbour-averaging passes; support_kernel_px: closing kernel that bounds where holes may be
    filled; seed: point sampling seed. Every field is part of the cache key (by name and value)."""

    n_points: int | None = None
    """Model points splatted per map; null: every point of the model."""
    fill_iterations: int = 8
    """Neighbour-averaging passes that fill holes between splatted points."""
    support_kernel_px: int = 7
    """Side of the closing kernel that bounds where holes may be filled, px."""
    seed: int = 0
    """Seed of the point sample."""


@dataclass(frozen=True)
class FrameCacheConfig:
    """The config section ``data.frame_cache``. enabled: read frames through the cache (built on first use);
    context: the region around the mask kept per frame, as a multiple of ``D/2 + margin_px`` (D the diagonal of
    the mask's tight box) beyond that half-size: the region is the square of half-side ``(1 + context)(D/2 +
    margin_px)`` about the box centre, clipped to the frame. 1.0 covers square crops, box jitter with
    ``1 + box_scale + 2 box_shift <= 1.46`` and roll up to 30° (without roll: ``<= 2``); a crop that needs more is
    read from the files (slower, same result). Part of the key."""

    enabled: bool = True
    """Read frames through the cache of decoded regions (built on first use)."""
    context: float = 1.0
    """The region kept around the mask, as a multiple of D/2 + margin_px beyond that half-size (D the diagonal of
    the mask's tight box); see the class docstring for what 1.0 covers."""


@dataclass(frozen=True)
class DataConfig(CropConfig):
    """The config section ``data``: which frames (root, tool, split, validation share, frame cap), how an item is
    built (the crop fields of `CropConfig`, ``augment``, ``pseudo_depth``, the model-point sample) and how it is
    loaded (workers, pseudo-depth cache). `PICODataset` reads the item-building fields; the rest is the loop's."""

    root: str = "data/demo"
    """A data set root in the SurgRIPE layout (`<root>/<tool>/<split>/...`)."""
    tool: str = "LND"
    """The instrument to train and test on: LND or MBF in SurgRIPE."""
    train_split: str = "TRAIN"
    """The split trained on; its frames are divided into training and validation by val_fraction."""
    val_fraction: float = 0.1
    """Share of train_split held out for validation, in [0, 1); the paper's 90:10 split is 0.1."""
    split_seed: int = 0
    """Seed of the training/validation split."""
    max_frames: int | None = None
    """Use only the first N frames of train_split (smoke runs); null: every frame."""
    n_model_points: int = 1024
    """Model points sampled per item (mm, model frame) for ADD and the points and projection terms."""
    model_points_seed: int = 0
    """Seed of that model-point sample."""
    num_workers: int = 2
    """DataLoader worker processes per training process; 0 loads in the main process."""
    cache_dir: str | None = None
    """Where pseudo-depth maps and decoded frame regions are cached; null: $PICO_CACHE_DIR, else
    ~/.cache/pico_dist (keys are content hashes, so one cache serves every root)."""
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    """Training-time augmentation (`data.augment.*`); never applied to validation or test frames."""
    pseudo_depth: PseudoDepthConfig = field(default_factory=PseudoDepthConfig)
    """How the depth head's target is rendered from the model and the pose (`data.pseudo_depth.*`)."""
    frame_cache: FrameCacheConfig = field(default_factory=FrameCacheConfig)
    """The cache of decoded frame regions under `<cache_dir>/frames` (`data.frame_cache.*`)."""

    def __post_init__(self) -> None:
        if self.image_size <= 0:
            raise FieldValueError("image_size", f"must be > 0, got {self.image_size}")
        if self.image_size % 32:
            raise FieldValueError(
                "image_size", f"must be a multiple of 32 (the encoder's stride), got {self.image_size}"
            )
        if self.max_frames is not None and self.max_frames < 1:
            raise FieldValueError("max_frames", f"must be >= 1 (or null: every TRAIN frame), got {self.max_frames}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise FieldValueError("val_fraction", f"must be in [0, 1), got {self.val_fraction}")
        if self.num_workers < 0:
            raise FieldValueError("num_workers", f"must be >= 0 (0: load in the main process), got {self.num_workers}")
        if self.n_model_points <= 0:
            raise FieldValueError("n_model_points", f"must be > 0, got {self.n_model_points}")
