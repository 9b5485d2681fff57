"""The typed job configuration: YAML files + dotted command-line overrides, validated by OmegaConf.

``load_config("configs/paper.yaml", ["data.root=/data/SurgRIPE", "loss.preset=rt+seg"])`` returns a `JobConfig`.
Its sections are the dataclasses the code itself takes, defined beside the code: ``data`` is
`pico_dist.data.dataset.DataConfig` (with the crop fields of `CropConfig`, ``data.augment`` = `AugmentConfig`,
``data.pseudo_depth`` = `PseudoDepthConfig`), ``loss`` is `pico_dist.losses.LossConfig`; ``model``, ``train``,
``eval`` and ``tracking`` are defined here. Every leaf is a dotted key (``data.augment.roll_deg``,
``loss.weights.rotation``), which is how overrides and sweeps name it. Choices are ``typing.Literal`` fields, which
OmegaConf (>= 2.4) validates; `ConfigError` names the key and, for a choice, the allowed values read from the type.
A config stored by an earlier version (``<output_dir>/config.yaml``, a checkpoint's ``config``) loads through
`config_from_dict`: the schema has only gained keys since (with defaults that keep the old behaviour), and a stored
key it no longer has fails with one message saying what to do (tested against fixtures in tests/data/old_configs).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException, ValidationError

from pico_dist.choices import FieldValueError, field_type, literal_values, not_one_of
from pico_dist.data.dataset import DataConfig
from pico_dist.losses import LossConfig

#: The encoders of `pico_dist.models.encoder.ENCODERS` (tested).
Encoder = Literal["resnet18", "resnet34", "resnet50"]


class ConfigError(ValueError):
    """A configuration file or override is invalid; the message names the key."""


@dataclass
class ModelSection:
    encoder: Encoder = "resnet50"
    encoder_weights: str | None = None  # none | imagenet | <path to a state dict>
    rotation: Literal["9d", "6d"] = "9d"  # 9d (paper: 9 values + SVD) | 6d
    rotation_init: Literal["random", "mean"] = "random"  # random (paper) | mean: the mean training rotation


@dataclass
class TrainSection:
    epochs: int = 50
    batch_size: int = 8  # per process
    lr: float = 1e-4
    weight_decay: float = 0.0
    grad_accum_steps: int = 1
    clip_grad_norm: float | None = None
    lr_schedule: Literal["none", "cosine", "step"] = "none"
    lr_step_epochs: int = 20
    lr_gamma: float = 0.1
    warmup_epochs: int = 0
    seed: int = 0
    # auto: bf16 on a GPU that has it, else no; bf16 on a CPU needs AVX512-BF16 (else fp32); fp16: GPU only
    mixed_precision: Literal["auto", "no", "bf16", "fp16"] = "auto"
    sync_batchnorm: bool = False  # SyncBatchNorm across ranks (GPU only)
    channels_last: bool = False  # channels-last memory order (faster convolutions with bf16 on CPUs and GPUs)
    patience: int = 10  # early stop after this many epochs without improvement
    monitor: str = "val/loss"
    monitor_mode: Literal["min", "max"] = "min"
    min_delta: float = 0.0
    resume: str = "none"  # none | auto (continue from <output_dir>/checkpoints/last.pt) | <path>
    output_dir: str = "runs/pico"
    max_steps_per_epoch: int | None = None
    log_every_steps: int = 10


@dataclass
class EvalSection:
    at_end: bool = True
    splits: list[str] = field(default_factory=lambda: ["TEST", "TEST_OCC"])
    # The headline's crop boxes. detector (the paper's test-time protocol): the most confident box of eval.detector
    # (`pico-dist train-detector`) + margin; without eval.detector, a warning and the mask boxes. mask: the
    # ground-truth mask box + margin, an upper bound, always evaluated beside the headline.
    box_source: Literal["mask", "detector"] = "detector"
    detector: str | None = None  # a detector.pt (or its folder), for box_source=detector
    batch_size: int = 16
    checkpoint: Literal["best", "last"] = "best"


@dataclass
class TrackingSection:
    enabled: bool = True
    tracking_uri: str | None = None  # default: $MLFLOW_TRACKING_URI, else sqlite:///<cwd>/mlflow.db
    experiment: str = "pico"
    run_name: str | None = None  # default: <preset>-<tool>-<encoder>-s<seed>, e.g. full-LND-resnet18-s0
    log_checkpoint: bool = True
    parent_run_id: str | None = None  # nest this run under a parent run (a sweep's trials)
    tags: dict[str, str] = field(default_factory=dict)  # extra tags of the run (a sweep's id and trial)
    # MLflow's system metrics (CPU, memory, GPU utilisation and memory): null = on when training on a GPU
    system_metrics: bool | None = None
    system_metrics_interval_s: float | None = None  # sampling interval; null: MLflow's (10 s)
    pose_images_every: int = 5  # every N epochs, a grid of validation crops with predicted/true axes; 0: never
    pose_images_count: int = 8  # crops in that grid


@dataclass
class JobConfig:
    data: DataConfig = field(default_factory=DataConfig)
    model: ModelSection = field(default_factory=ModelSection)
    loss: LossConfig = field(default_factory=LossConfig)
    train: TrainSection = field(default_factory=TrainSection)
    eval: EvalSection = field(default_factory=EvalSection)
    tracking: TrackingSection = field(default_factory=TrackingSection)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _validate(cfg: JobConfig) -> None:
    """What the types cannot say (choices, unknown loss terms and negative weights are checked on the way in)."""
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
    d = cfg.data
    if d.max_frames is not None and d.max_frames < 1:
        raise ConfigError(f"data.max_frames: must be >= 1 (or null: every TRAIN frame), got {d.max_frames}")
    if not 0.0 <= d.val_fraction < 1.0:
        raise ConfigError(f"data.val_fraction: must be in [0, 1), got {d.val_fraction}")
    if d.num_workers < 0:
        raise ConfigError(f"data.num_workers: must be >= 0 (0: load in the main process), got {d.num_workers}")
    if d.n_model_points <= 0:
        raise ConfigError(f"data.n_model_points: must be > 0, got {d.n_model_points}")
    if cfg.eval.at_end and not cfg.eval.splits:
        raise ConfigError("eval.splits: is empty; name the splits to evaluate (e.g. [TEST, TEST_OCC]) or set "
                          "eval.at_end=false")  # fmt: skip
    if cfg.data.image_size % 32:
        raise ConfigError(
            f"data.image_size: must be a multiple of 32 (the encoder's stride), got {cfg.data.image_size}"
        )
    if cfg.train.lr < 0:
        raise ConfigError(f"train.lr: must be >= 0, got {cfg.train.lr}")
    t = cfg.tracking
    if t.pose_images_every < 0:
        raise ConfigError(f"tracking.pose_images_every: must be >= 0 (0: never), got {t.pose_images_every}")
    if t.pose_images_count <= 0:
        raise ConfigError(f"tracking.pose_images_count: must be > 0, got {t.pose_images_count}")
    if t.system_metrics_interval_s is not None and t.system_metrics_interval_s <= 0:
        raise ConfigError(f"tracking.system_metrics_interval_s: must be > 0, got {t.system_metrics_interval_s}")


def _config_error(e: OmegaConfBaseException, where: str) -> ConfigError:
    """One line naming the key; a bad choice lists the values its ``Literal`` type allows."""
    key = getattr(e, "full_key", None) or "?"
    allowed = literal_values(field_type(JobConfig, key))
    if isinstance(e, ValidationError) and allowed is not None:
        value = getattr(e, "value", None)
        msg = not_one_of(value, allowed)
        if isinstance(value, bool):
            msg += " (YAML reads an unquoted no/yes/on/off as a boolean: quote it, e.g. 'no')"
    else:
        msg = str(e).splitlines()[0]
    return ConfigError(f"{key}: {msg}{where}")


def _to_object(node: DictConfig, prefix: str = "") -> Any:
    """The dataclass of a merged structured config; a `FieldValueError` from a section's ``__post_init__`` (e.g. an
    unknown loss term) becomes a `ConfigError` naming the dotted key. Nested sections are built first, so the error
    names the innermost one."""
    for name in node:
        child = node[name]
        if isinstance(child, DictConfig) and dataclasses.is_dataclass(OmegaConf.get_type(child)):
            _to_object(child, f"{prefix}{name}.")
    try:
        return OmegaConf.to_object(node)
    except FieldValueError as e:
        raise ConfigError(f"{prefix}{e.key}: {e.message}") from e


def _build(layers: list[Any], where: str) -> JobConfig:
    try:
        cfg: JobConfig = _to_object(OmegaConf.merge(OmegaConf.structured(JobConfig), *layers))
    except OmegaConfBaseException as e:
        raise _config_error(e, where) from e
    except ConfigError as e:
        raise ConfigError(f"{e}{where}") from e
    try:
        _validate(cfg)
    except ConfigError as e:
        raise ConfigError(f"{e}{where}") from e
    return cfg


def yaml_problem(e: yaml.YAMLError) -> str:
    """PyYAML's error in one line with its position: ``line 4, column 1: did not find expected ',' or ']' while
    parsing a flow sequence started at line 3``."""
    mark, context_mark = getattr(e, "problem_mark", None), getattr(e, "context_mark", None)
    what = str(getattr(e, "problem", None) or str(e).splitlines()[0])
    context = getattr(e, "context", None)
    if context:
        started = context_mark is not None and mark is not None and context_mark.line != mark.line
        what += f" {context}" + (f" started at line {context_mark.line + 1}" if started else "")
    mark = mark or context_mark
    return f"line {mark.line + 1}, column {mark.column + 1}: {what}" if mark is not None else what


def _yaml_error(path: Path, e: yaml.YAMLError) -> ConfigError:
    """``<file>: not valid YAML (line L, column C: what)``."""
    return ConfigError(f"{path}: not valid YAML ({yaml_problem(e)})")


def _file_layer(path: Path) -> DictConfig:
    """The YAML file as a layer; one line naming the file (and the line) when it is not a YAML mapping."""
    if path.is_dir():
        raise ConfigError(f"{path}: is a folder, not a config file (e.g. configs/paper.yaml)")
    if not path.is_file():
        raise ConfigError(f"{path}: config file does not exist")
    try:
        text = path.read_text()
    except UnicodeDecodeError as e:
        why = f"{e.reason} at byte {e.start}"
        raise ConfigError(f"{path}: not a text (UTF-8) file, so not a YAML config ({why})") from e
    try:
        layer = OmegaConf.create(text) if text.strip() else OmegaConf.create()
        top = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise _yaml_error(path, e) from e
    except OmegaConfBaseException as e:
        raise ConfigError(f"{path}: {str(e).splitlines()[0]}") from e
    if top is not None and not isinstance(top, dict):
        raise ConfigError(
            f"{path}: the top level must be a mapping of sections (data:, model:, loss:, train:, eval:, tracking:), "
            f"got {_yaml_kind(top)}"
        )
    return layer


def _yaml_kind(value: Any) -> str:
    if isinstance(value, list):
        return f"a list of {len(value)} item{'s' if len(value) != 1 else ''}"
    return f"{type(value).__name__} {value!r}"[:80]


def load_config(path: str | Path | None = None, overrides: Sequence[str] = ()) -> JobConfig:
    """Schema defaults <- YAML file <- dotted overrides (``section.key=value``), validated.

    An error names the key and where its value came from: ``train.epochs: must be > 0, got 0 (configs/x.yaml)`` for
    the file, ``... (override train.epochs=0)`` for the command line (the first override that makes the config
    invalid); a file that is not YAML names its line."""
    layers: list[Any] = []
    where = f" ({path})" if path else ""
    if path is not None:
        layers.append(_file_layer(Path(path)))
    bad = [o for o in overrides if "=" not in o or not o.split("=", 1)[0].strip()]
    if bad:
        raise ConfigError(f"overrides must look like section.key=value, got {bad}")
    if not overrides:
        return _build(layers, where)
    try:
        return _build([*layers, _overrides_layer(overrides)], "")
    except ConfigError as e:
        error: ConfigError = e
    except OmegaConfBaseException as e:  # a key the overrides' own layer cannot take
        error = _config_error(e, "")
    key = str(error).split(": ", 1)[0]
    culprit = _override_of(key, overrides)
    if culprit is None and (key == "?" or path is None):
        culprit = _first_breaking(layers, overrides)
    raise ConfigError(f"{error}{f' (override {culprit})' if culprit else where}") from error


def _override_of(key: str, overrides: Sequence[str]) -> str | None:
    """The last override that sets ``key``, a key inside it or the section holding it (the value that won)."""
    for override in reversed(overrides):
        k = override.split("=", 1)[0]
        if k == key or k.startswith(f"{key}.") or key.startswith(f"{k}."):
            return override
    return None


def _first_breaking(layers: list[Any], overrides: Sequence[str]) -> str | None:
    """The first override after which the config no longer builds (the file's layers alone do)."""
    for i, override in enumerate(overrides):
        try:
            _build([*layers, _overrides_layer(overrides[: i + 1])], "")
        except (ConfigError, OmegaConfBaseException):
            return override
    return None


def _overrides_layer(overrides: Sequence[str]) -> DictConfig:
    """``key=value`` overrides as one layer, values parsed as YAML, except that a choice is taken as written: YAML
    reads ``train.mixed_precision=no`` as false."""
    layer = OmegaConf.create()
    for override in overrides:
        key, text = override.split("=", 1)
        if text in (literal_values(field_type(JobConfig, key)) or ()):
            OmegaConf.update(layer, key, text)
            continue
        try:
            layer.merge_with_dotlist([override])
        except yaml.YAMLError as e:
            problem = yaml_problem(e).split(": ", 1)[-1]  # the position is within the value, not a file
            raise ConfigError(f"{key}: {text!r} is not a YAML value ({problem})") from e
    return layer


def config_from_dict(d: dict[str, Any]) -> JobConfig:
    """A JobConfig from its ``to_dict()`` form (as stored in checkpoints and ``config.yaml``), validated against
    today's schema. Configs stored by earlier versions load unchanged (the schema only gained keys since); one that
    does not fit says which key and what to do."""
    try:
        return _build([d], " (stored config)")
    except ConfigError as e:
        raise ConfigError(
            f"{e} — this config was written by a different pico_dist version; edit or drop that key (a checkpoint's "
            'config is ckpt["config"]), or load it with the version that wrote it'
        ) from e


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
