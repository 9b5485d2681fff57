"""The typed job configuration: YAML files + dotted command-line overrides, validated by OmegaConf.

``load_config("configs/paper.yaml", ["data.root=/data/SurgRIPE", "loss.preset=rt+seg"])`` returns a `JobConfig`.
Unknown keys and wrong types are errors that name the key (`ConfigError`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from pico_dist.data.augment import AugmentConfig
from pico_dist.data.dataset import CropConfig, DatasetConfig
from pico_dist.data.pseudo_depth import PseudoDepthParams
from pico_dist.losses import PRESETS, LossConfig


class ConfigError(ValueError):
    """A configuration file or override is invalid; the message names the key."""


@dataclass
class AugmentSection:
    photometric: bool = False
    box_shift: float = 0.0
    box_scale: float = 0.0
    roll_deg: float = 0.0


@dataclass
class DataSection:
    root: str = "data/demo"  # a SurgRIPE-layout root
    tool: str = "LND"
    train_split: str = "TRAIN"
    val_fraction: float = 0.1  # the paper's 90:10 split of TRAIN
    split_seed: int = 0
    max_frames: int | None = None  # use only the first N TRAIN frames (smoke tests)
    image_size: int = 224
    margin_px: float = 30.0
    square: bool = False
    scale_invariant_z: bool = False
    allocentric: bool = False  # rotation relative to the crop's viewing ray (off in the paper)
    n_model_points: int = 1024
    num_workers: int = 2
    cache_dir: str | None = None  # pseudo-depth cache; default $PICO_CACHE_DIR or ~/.cache/pico_dist
    augment: AugmentSection = field(default_factory=AugmentSection)

    def dataset_config(self) -> DatasetConfig:
        return DatasetConfig(
            crop=CropConfig(self.image_size, self.margin_px, self.square, self.scale_invariant_z, self.allocentric),
            augment=AugmentConfig(**asdict(self.augment)),
            pseudo_depth=PseudoDepthParams(),
            n_model_points=self.n_model_points,
        )


@dataclass
class ModelSection:
    encoder: str = "resnet50"
    encoder_weights: str | None = None  # none | imagenet | <path to a state dict>
    rotation: str = "9d"  # 9d (paper: 9 values + SVD) | 6d
    rotation_init: str = "random"  # random (paper) | mean: the rotation head starts at the mean training rotation


@dataclass
class LossSection:
    preset: str = "full"
    weights: dict[str, float] = field(default_factory=dict)  # per-term overrides of the preset's weights
    depth_si_lambda: float = 1.0
    projection_hull: str = "concave"
    projection_hull_ratio: float = 0.3
    projection_hull_points: int = 256
    soft_points: int = 512
    soft_grid_px: int = 56
    soft_sigma_px: float = 1.0

    def loss_config(self) -> LossConfig:
        if self.preset not in PRESETS:
            raise ConfigError(f"loss.preset: unknown preset {self.preset!r}; choose one of {sorted(PRESETS)}")
        options = {k: v for k, v in asdict(self).items() if k not in ("preset", "weights")}
        try:
            return LossConfig(weights={**PRESETS[self.preset], **self.weights}, **options)
        except ValueError as e:
            raise ConfigError(f"loss.weights: {e}") from e


@dataclass
class TrainSection:
    epochs: int = 50
    batch_size: int = 8  # per process
    lr: float = 1e-4
    weight_decay: float = 0.0
    grad_accum_steps: int = 1
    clip_grad_norm: float | None = None
    lr_schedule: str = "none"  # none | cosine | step
    lr_step_epochs: int = 20
    lr_gamma: float = 0.1
    warmup_epochs: int = 0
    seed: int = 0
    mixed_precision: str = "auto"  # auto (bf16 on a GPU that has it, else no) | no | bf16 (GPU; CPU: AVX512-BF16)|fp16
    sync_batchnorm: bool = False  # SyncBatchNorm across ranks (GPU only)
    channels_last: bool = False  # channels-last memory order (faster convolutions with bf16 on CPUs and GPUs)
    patience: int = 10  # early stop after this many epochs without improvement
    monitor: str = "val/loss"
    monitor_mode: str = "min"  # min | max
    min_delta: float = 0.0
    resume: str = "none"  # none | auto (continue from <output_dir>/checkpoints/last.pt) | <path>
    output_dir: str = "runs/pico"
    max_steps_per_epoch: int | None = None
    log_every_steps: int = 10


@dataclass
class EvalSection:
    at_end: bool = True
    splits: list[str] = field(default_factory=lambda: ["TEST", "TEST_OCC"])
    box_source: str = "mask"  # mask (ground-truth mask box + margin); a detector plugs in later
    batch_size: int = 16
    checkpoint: str = "best"  # best | last


@dataclass
class TrackingSection:
    enabled: bool = True
    tracking_uri: str | None = None  # default: $MLFLOW_TRACKING_URI, else sqlite:///<cwd>/mlflow.db
    experiment: str = "pico"
    run_name: str | None = None
    log_checkpoint: bool = True


@dataclass
class JobConfig:
    data: DataSection = field(default_factory=DataSection)
    model: ModelSection = field(default_factory=ModelSection)
    loss: LossSection = field(default_factory=LossSection)
    train: TrainSection = field(default_factory=TrainSection)
    eval: EvalSection = field(default_factory=EvalSection)
    tracking: TrackingSection = field(default_factory=TrackingSection)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


CHOICES: dict[str, tuple[str, ...]] = {
    "model.encoder": ("resnet18", "resnet34", "resnet50"),
    "model.rotation": ("9d", "6d"),
    "model.rotation_init": ("random", "mean"),
    "train.lr_schedule": ("none", "cosine", "step"),
    "train.mixed_precision": ("auto", "no", "bf16", "fp16"),
    "train.monitor_mode": ("min", "max"),
    "eval.box_source": ("mask",),
    "eval.checkpoint": ("best", "last"),
    "loss.projection_hull": ("concave", "convex"),
}


def _validate(cfg: JobConfig) -> None:
    for key, allowed in CHOICES.items():
        section, name = key.split(".")
        value = getattr(getattr(cfg, section), name)
        if value not in allowed:
            raise ConfigError(f"{key}: {value!r} is not one of {list(allowed)}")
    positive = {
        "train.epochs": cfg.train.epochs,
        "train.batch_size": cfg.train.batch_size,
        "train.grad_accum_steps": cfg.train.grad_accum_steps,
        "data.image_size": cfg.data.image_size,
        "eval.batch_size": cfg.eval.batch_size,
    }
    for key, value in positive.items():
        if value <= 0:
            raise ConfigError(f"{key}: must be > 0, got {value}")
    if cfg.data.image_size % 32:
        raise ConfigError(
            f"data.image_size: must be a multiple of 32 (the encoder's stride), got {cfg.data.image_size}"
        )
    if cfg.train.lr < 0:
        raise ConfigError(f"train.lr: must be >= 0, got {cfg.train.lr}")
    cfg.loss.loss_config()  # raises ConfigError naming loss.preset / loss.weights


def load_config(path: str | Path | None = None, overrides: Sequence[str] = ()) -> JobConfig:
    """Schema defaults <- YAML file <- dotted overrides (``section.key=value``), validated."""
    schema = OmegaConf.structured(JobConfig)
    try:
        layers = [schema]
        if path is not None:
            p = Path(path)
            if not p.is_file():
                raise ConfigError(f"{p}: config file does not exist")
            layers.append(OmegaConf.load(p))
        bad = [o for o in overrides if "=" not in o]
        if bad:
            raise ConfigError(f"overrides must look like section.key=value, got {bad}")
        layers.append(OmegaConf.from_dotlist(list(overrides)))
        merged = OmegaConf.merge(*layers)
        cfg: JobConfig = OmegaConf.to_object(merged)  # type: ignore[assignment]
    except OmegaConfBaseException as e:
        key = getattr(e, "full_key", None)
        msg = str(e).splitlines()[0]
        where = f" ({path})" if path else ""
        raise ConfigError(f"{key or '?'}: {msg}{where}") from e
    _validate(cfg)
    return cfg


def config_from_dict(d: dict[str, Any]) -> JobConfig:
    """A JobConfig from its ``to_dict()`` form (as stored in checkpoints), validated against the schema."""
    try:
        cfg: JobConfig = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(JobConfig), d))  # type: ignore
    except OmegaConfBaseException as e:
        raise ConfigError(f"{getattr(e, 'full_key', '?')}: {str(e).splitlines()[0]} (stored config)") from e
    _validate(cfg)
    return cfg


def save_config(cfg: JobConfig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(OmegaConf.to_yaml(OmegaConf.structured(cfg)))
    return path


def flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """{"train": {"lr": 1e-4}} -> {"train.lr": 1e-4} (for MLflow params)."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and v and k != "weights":
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out
