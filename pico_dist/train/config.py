"""The typed job configuration: YAML files + dotted command-line overrides, validated by OmegaConf.

``load_config("configs/paper.yaml", ["data.root=/data/SurgRIPE", "loss.preset=rt+seg"])`` returns a `JobConfig`.
Its sections are the dataclasses the code itself takes, defined beside the code: ``data`` is
`pico_dist.data.config.DataConfig` (with the crop fields of `CropConfig`, ``data.augment`` = `AugmentConfig`,
``data.pseudo_depth`` = `PseudoDepthConfig`), ``loss`` is `pico_dist.losses.LossConfig`; ``model``, ``train``,
``eval`` and ``tracking`` are defined here, ``train`` as one section per concept (``train.optimizer``,
``train.schedule``, ``train.precision``, ``train.early_stopping``, ``train.output``). Every leaf is a dotted key
(``data.augment.roll_deg``, ``train.optimizer.lr``), which is how overrides and sweeps name it, and has an
attribute docstring (the generated config reference shows it). Every section is a frozen dataclass that checks its
own fields in ``__post_init__`` (`FieldValueError`, which becomes a `ConfigError` naming the dotted key); change one
with `dataclasses.replace`. Choices are ``typing.Literal`` fields, which OmegaConf (>= 2.4) validates; `ConfigError`
names the key and, for a choice, the allowed values read from the type.
A config stored by an earlier version (``<output_dir>/config.yaml``, a checkpoint's ``config``) loads through
`config_from_dict`: the schema has gained keys since (with defaults that keep the old behaviour) and renamed some
(`RENAMED_KEYS`, read by their new names; in a YAML file or an override with a `RenamedKeyWarning`), and a stored
key it no longer has fails with one message saying what to do (tested against fixtures in tests/data/old_configs).
"""

from __future__ import annotations

import copy
import dataclasses
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml
from omegaconf import DictConfig, ListConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException, ValidationError

from pico_dist.choices import FieldValueError, check_choices, field_type, holds_text, literal_values, not_one_of
from pico_dist.data.config import DataConfig
from pico_dist.losses import LossConfig

#: The encoders of `pico_dist.models.encoder.ENCODERS` (tested).
Encoder = Literal["resnet18", "resnet34", "resnet50"]


class ConfigError(ValueError):
    """A configuration file or override is invalid; the message names the key."""


class RenamedKeyWarning(FutureWarning):
    """A YAML file or an override names a key by its old name (`RENAMED_KEYS`); the message names the key now."""


#: Keys renamed when ``train`` was split into one section per concept: old dotted key -> the key now; None: a key
#: that never had an effect, dropped. An old key keeps working: in a stored config (`config_from_dict`: a
#: checkpoint's ``config``, ``<output_dir>/config.yaml``) silently, in a YAML file or an override with one
#: `RenamedKeyWarning` naming the new key.
RENAMED_KEYS: dict[str, str | None] = {
    "train.lr": "train.optimizer.lr",
    "train.weight_decay": "train.optimizer.weight_decay",
    "train.clip_grad_norm": "train.optimizer.clip_grad_norm",
    "train.lr_schedule": "train.schedule.name",
    "train.lr_step_epochs": "train.schedule.step_epochs",
    "train.lr_gamma": "train.schedule.gamma",
    "train.warmup_epochs": "train.schedule.warmup_epochs",
    "train.mixed_precision": "train.precision.mixed_precision",
    "train.channels_last": "train.precision.channels_last",
    "train.monitor": "train.early_stopping.monitor",
    "train.monitor_mode": "train.early_stopping.mode",
    "train.patience": "train.early_stopping.patience",
    "train.min_delta": "train.early_stopping.min_delta",
    "train.output_dir": "train.output.dir",
    "train.resume": "train.output.resume",
    "train.log_every_steps": None,  # read by nothing: metrics are logged once per epoch
}


@dataclass(frozen=True)
class ModelSection:
    """The config section ``model``: the network, `pico_dist.models.PICO`."""

    encoder: Encoder = "resnet50"
    """The U-Net's ResNet encoder (the paper: resnet50)."""
    encoder_weights: str | None = None
    """The encoder's initial weights: none (random), imagenet (torchvision's ImageNet weights, downloaded once)
    or the path to a state dict."""
    rotation: Literal["9d", "6d"] = "9d"
    """The rotation head's output: 9d (the paper: 9 values projected onto SO(3) by SVD) or 6d (two columns,
    Gram-Schmidt)."""
    rotation_init: Literal["random", "mean"] = "random"
    """How the rotation head starts: random (the paper) or mean (it outputs the mean training rotation)."""

    def __post_init__(self) -> None:
        check_choices(self)


@dataclass(frozen=True)
class OptimizerSection:
    """The config section ``train.optimizer``: Adam, and the clipping of its gradients."""

    lr: float = 1e-4
    """Adam's learning rate, >= 0; train.schedule scales it per epoch. The paper: 1e-4."""
    weight_decay: float = 0.0
    """Adam's weight decay (an L2 penalty added to the gradient, not AdamW's decoupled decay), >= 0; 0: none."""
    clip_grad_norm: float | None = None
    """Clip the gradients' total L2 norm to at most this before each optimiser step, >= 0; null or 0: no
    clipping."""

    def __post_init__(self) -> None:
        if self.lr < 0:
            raise FieldValueError("lr", f"must be >= 0, got {self.lr}")
        if self.weight_decay < 0:
            raise FieldValueError("weight_decay", f"must be >= 0, got {self.weight_decay}")
        if self.clip_grad_norm is not None and self.clip_grad_norm < 0:
            raise FieldValueError("clip_grad_norm", f"must be >= 0 (null or 0: no clipping), got {self.clip_grad_norm}")


@dataclass(frozen=True)
class ScheduleSection:
    """The config section ``train.schedule``: the learning rate of each epoch, train.optimizer.lr times a factor: a
    linear warm-up, then constant, cosine or step decay."""

    name: Literal["none", "cosine", "step"] = "none"
    """The decay after the warm-up: none (constant), cosine (half a cosine from lr down towards 0 at the last of
    train.epochs) or step (times gamma every step_epochs epochs)."""
    step_epochs: int = 20
    """step: epochs between two decays (counted after the warm-up), >= 1."""
    gamma: float = 0.1
    """step: the factor of each decay, > 0."""
    warmup_epochs: int = 0
    """Epochs of linear warm-up, >= 0 (0: none): epoch e (from 0) trains at lr·(e+1)/(warmup_epochs+1)."""

    def __post_init__(self) -> None:
        check_choices(self)
        if self.step_epochs < 1:
            raise FieldValueError("step_epochs", f"must be >= 1, got {self.step_epochs}")
        if self.gamma <= 0:
            raise FieldValueError("gamma", f"must be > 0, got {self.gamma}")
        if self.warmup_epochs < 0:
            raise FieldValueError("warmup_epochs", f"must be >= 0 (0: no warm-up), got {self.warmup_epochs}")


@dataclass(frozen=True)
class PrecisionSection:
    """The config section ``train.precision``: the number format and memory order the network computes in."""

    mixed_precision: Literal["auto", "no", "bf16", "fp16"] = "auto"
    """Autocast: auto (bf16 on a GPU that has it, else no), no (fp32), bf16 (on a CPU only with native bf16,
    AVX512-BF16/AMX, else fp32 with a warning) or fp16 (GPU only). Quote no in YAML ('no')."""
    channels_last: bool = False
    """Channels-last memory order of the network and its input: faster convolutions with bf16 on CPUs and on GPUs'
    tensor cores; the same values."""

    def __post_init__(self) -> None:
        check_choices(self)


@dataclass(frozen=True)
class EarlyStoppingSection:
    """The config section ``train.early_stopping``: the validation value judged after each epoch; it picks the
    best checkpoint (best.pt) and ends the run once it stops improving."""

    monitor: str = "val/loss"
    """The value judged: a key of the epoch's logs (val/loss, val/rot_error_deg, val/trans_error_mm, ...; a key
    that is not logged fails after the first epoch, naming those that are)."""
    mode: Literal["min", "max"] = "min"
    """min: lower is better (losses, errors); max: higher is better."""
    patience: int = 10
    """Stop after this many epochs in a row without improvement, >= 1 (the paper: 10); train.epochs or more: never
    stop early."""
    min_delta: float = 0.0
    """An improvement must beat the best value so far by more than this, in the monitored value's unit; >= 0."""

    def __post_init__(self) -> None:
        check_choices(self)
        if not self.monitor:
            raise FieldValueError("monitor", "is empty; name a logged value, e.g. val/loss")
        if self.patience < 1:
            raise FieldValueError("patience", f"must be >= 1, got {self.patience}")
        if self.min_delta < 0:
            raise FieldValueError("min_delta", f"must be >= 0, got {self.min_delta}")


@dataclass(frozen=True)
class OutputSection:
    """The config section ``train.output``: the run folder, and whether the run continues an earlier one."""

    dir: str = "runs/pico"
    """The run folder: config.yaml, checkpoints/ (last.pt, best.pt), history.json, summary.json, eval/,
    training_curves.png and the tracking outbox."""
    resume: str = "none"
    """none: a new run (refused in a folder holding a previous run, unless --overwrite); auto: continue from
    <dir>/checkpoints/last.pt if it exists, else start afresh (sweep trials, restarted jobs); a path: continue from
    that checkpoint."""

    def __post_init__(self) -> None:
        if not self.dir:
            raise FieldValueError("dir", "is empty; name the run folder, e.g. runs/pico")
        if not self.resume:
            raise FieldValueError("resume", "is empty; none, auto or the path of a checkpoint")


@dataclass(frozen=True)
class TrainSection:
    """The config section ``train``: the loop itself (epochs, batches, accumulation, seed) and, one section each, the
    optimiser, the learning-rate schedule, the precision, early stopping and the run folder."""

    epochs: int = 50
    """Epochs to train at most (early stopping may end the run sooner), > 0. The paper: 50."""
    batch_size: int = 8
    """Frames per training (and validation) batch per process, > 0; the global batch is batch_size × processes ×
    grad_accum_steps. The paper: 8."""
    grad_accum_steps: int = 1
    """Batches whose gradients are averaged into each optimiser step, > 0."""
    seed: int = 0
    """Seed of the initial weights, the shuffling and the augmentation (epoch e draws from seed + e, so a resumed
    run draws as an uninterrupted one). The training/validation split has its own, data.split_seed."""
    sync_batchnorm: bool = False
    """Batch-norm statistics over the batches of all processes (SyncBatchNorm), not each process's own; used on
    GPUs with more than one process."""
    max_steps_per_epoch: int | None = None
    """End each epoch after this many batches, >= 1 (smoke runs); null: every batch of the training set."""
    optimizer: OptimizerSection = field(default_factory=OptimizerSection)
    """The optimiser (`train.optimizer.*`)."""
    schedule: ScheduleSection = field(default_factory=ScheduleSection)
    """The learning rate per epoch (`train.schedule.*`)."""
    precision: PrecisionSection = field(default_factory=PrecisionSection)
    """Mixed precision and memory order (`train.precision.*`)."""
    early_stopping: EarlyStoppingSection = field(default_factory=EarlyStoppingSection)
    """The monitored value, best checkpoint and early stop (`train.early_stopping.*`)."""
    output: OutputSection = field(default_factory=OutputSection)
    """The run folder and resuming (`train.output.*`)."""

    def __post_init__(self) -> None:
        for name in ("epochs", "batch_size", "grad_accum_steps"):
            value = getattr(self, name)
            if value <= 0:
                raise FieldValueError(name, f"must be > 0, got {value}")
        if self.max_steps_per_epoch is not None and self.max_steps_per_epoch < 1:
            raise FieldValueError(
                "max_steps_per_epoch", f"must be >= 1 (or null: every batch), got {self.max_steps_per_epoch}"
            )


@dataclass(frozen=True)
class EvalSection:
    """The config section ``eval``: the evaluation on the test splits after training."""

    at_end: bool = True
    """Evaluate on eval.splits after training, with the checkpoint eval.checkpoint."""
    splits: list[str] = field(default_factory=lambda: ["TEST", "TEST_OCC"])
    """The test splits evaluated (SurgRIPE's TEST and TEST_OCC)."""
    box_source: Literal["mask", "detector"] = "detector"
    """The headline's crop boxes. detector (the paper's test-time protocol): the most confident box of
    eval.detector plus margin_px; without eval.detector, a warning and the mask boxes. mask: the ground-truth
    mask box plus margin_px, an upper bound, always evaluated beside the headline."""
    detector: str | None = None
    """A detector.pt written by `pico-dist train-detector` (or its folder), for box_source=detector."""
    batch_size: int = 16
    """Frames per evaluation batch, > 0."""
    checkpoint: Literal["best", "last"] = "best"
    """Which checkpoint is evaluated: best (by train.early_stopping.monitor) or last."""

    def __post_init__(self) -> None:
        check_choices(self)
        if self.batch_size <= 0:
            raise FieldValueError("batch_size", f"must be > 0, got {self.batch_size}")
        if self.at_end and not self.splits:
            raise FieldValueError(
                "splits", "is empty; name the splits to evaluate (e.g. [TEST, TEST_OCC]) or set eval.at_end=false"
            )


@dataclass(frozen=True)
class TrackingSection:
    """The config section ``tracking``: the MLflow run of the training (its params are the flattened config)."""

    enabled: bool = True
    """Log the run to MLflow."""
    tracking_uri: str | None = None
    """The MLflow tracking URI (a server's http(s) URL, sqlite:///..., postgresql://...); null:
    $MLFLOW_TRACKING_URI, else sqlite:///<cwd>/mlflow.db."""
    experiment: str = "pico"
    """The MLflow experiment the run goes to (created when missing)."""
    run_name: str | None = None
    """The run's name; null: <preset>-<tool>-<encoder>-s<seed>, e.g. full-LND-resnet18-s0."""
    log_checkpoint: bool = True
    """Log the evaluated checkpoint as a run artifact."""
    parent_run_id: str | None = None
    """Nest this run under a parent run (a sweep's trials under the sweep's run)."""
    tags: dict[str, str] = field(default_factory=dict)
    """Extra tags of the run (a sweep's id and trial)."""
    system_metrics: bool | None = None
    """MLflow's system metrics (CPU, memory, GPU utilisation and memory); null: on when training on a GPU."""
    system_metrics_interval_s: float | None = None
    """Their sampling interval, s; null: MLflow's (10 s)."""
    pose_images_every: int = 5
    """Every N epochs, log a grid of validation crops with the predicted and true axes drawn, >= 0; 0: never."""
    pose_images_count: int = 8
    """Crops in that grid, > 0."""

    def __post_init__(self) -> None:
        if self.pose_images_every < 0:
            raise FieldValueError("pose_images_every", f"must be >= 0 (0: never), got {self.pose_images_every}")
        if self.pose_images_count <= 0:
            raise FieldValueError("pose_images_count", f"must be > 0, got {self.pose_images_count}")
        if self.system_metrics_interval_s is not None and self.system_metrics_interval_s <= 0:
            raise FieldValueError("system_metrics_interval_s", f"must be > 0, got {self.system_metrics_interval_s}")


@dataclass(frozen=True)
class JobConfig:
    """The whole job: one field per config section (YAML's top-level keys)."""

    data: DataConfig = field(default_factory=DataConfig)
    """Which frames, how an item is built and loaded (`data.*`)."""
    model: ModelSection = field(default_factory=ModelSection)
    """The network (`model.*`)."""
    loss: LossConfig = field(default_factory=LossConfig)
    """The weighted loss terms (`loss.*`)."""
    train: TrainSection = field(default_factory=TrainSection)
    """The training loop and its optimiser, schedule, precision, early stopping and run folder (`train.*`)."""
    eval: EvalSection = field(default_factory=EvalSection)
    """The evaluation on the test splits after training (`eval.*`)."""
    tracking: TrackingSection = field(default_factory=TrackingSection)
    """The MLflow run (`tracking.*`)."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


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
            _to_object(child, f"{prefix}{name!s}.")
    try:
        return OmegaConf.to_object(node)
    except FieldValueError as e:
        raise ConfigError(f"{prefix}{e.key}: {e.message}") from e


def _build(layers: list[Any], where: str) -> JobConfig:
    """The config of the merged layers. Each section checks its own fields (`FieldValueError` in its
    ``__post_init__``, OmegaConf the types and ``Literal`` choices); no check spans two sections yet."""
    try:
        merged = OmegaConf.merge(OmegaConf.structured(JobConfig), *layers)
        assert isinstance(merged, DictConfig)  # merged into a structured config's DictConfig
        return _to_object(merged)
    except OmegaConfBaseException as e:
        raise _config_error(e, where) from e
    except ConfigError as e:
        raise ConfigError(f"{e}{where}") from e


def renamed_key(key: str) -> tuple[str | None, str | None]:
    """(the key now, the old key it was written with) of a dotted key (or one below it) per `RENAMED_KEYS`:
    ``train.lr`` -> ``("train.optimizer.lr", "train.lr")``; ``(None, old)`` for a dropped key; ``(key, None)``
    for a key that was not renamed."""
    for old, new in RENAMED_KEYS.items():
        if key == old or key.startswith(f"{old}."):
            return (None if new is None else new + key[len(old) :]), old
    return key, None


def _warn_renamed(old: str, new: str | None, where: str) -> None:
    if new is None:
        message = f"{old}: an old key that never had an effect (metrics are logged once per epoch), ignored{where}"
        warnings.warn(f"{message}; remove it", RenamedKeyWarning, stacklevel=2)
    else:
        warnings.warn(f"{old}: an old key, read as {new}{where}; write {new}", RenamedKeyWarning, stacklevel=2)


def _section_of(layer: dict[str, Any], path: list[str]) -> dict[str, Any] | None:
    """The dict at ``path`` in ``layer``, made where missing (or null); None where a value that is not a mapping
    is in the way."""
    node: Any = layer
    for part in path:
        if node.get(part) is None:
            node[part] = {}
        node = node[part]
        if not isinstance(node, dict):
            return None
    return node


def _renamed_layer(layer: dict[Any, Any], where: str | None) -> dict[Any, Any]:
    """A copy of ``layer`` (nested dicts: a stored config or a YAML file) with its old keys (`RENAMED_KEYS`) moved to
    their new places; ``where`` `` (configs/x.yaml)``: warn once per old key, naming it (None: a stored config,
    silently). Setting a key under both names is an error."""
    out = copy.deepcopy(layer)
    for old, new in RENAMED_KEYS.items():
        *path, name = old.split(".")
        parent: Any = out
        for part in path:
            parent = parent.get(part) if isinstance(parent, dict) else None
        if not isinstance(parent, dict) or name not in parent:
            continue
        value = parent.pop(name)
        if where is not None:
            _warn_renamed(old, new, where)
        if new is None:
            continue
        *new_path, new_name = new.split(".")
        target = _section_of(out, new_path)
        if target is None:  # e.g. train.optimizer: 5; the schema says what is wrong with it
            parent[name] = value
        elif new_name in target:
            raise ConfigError(f"{old}: the old name of {new}, which is set too; keep {new}{where or ''}")
        else:
            target[new_name] = value
    return out


def yaml_problem(e: yaml.YAMLError) -> str:
    """PyYAML's error in one line with its position: ``line 4, column 1: did not find expected ',' or ']' while
    parsing a flow sequence started at line 3``."""
    mark, context_mark = getattr(e, "problem_mark", None), getattr(e, "context_mark", None)
    what = str(getattr(e, "problem", None) or str(e).splitlines()[0])
    context = getattr(e, "context", None)
    if context:
        what += f" {context}"
        if context_mark is not None and mark is not None and context_mark.line != mark.line:
            what += f" started at line {context_mark.line + 1}"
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
    if not isinstance(top, dict | None) or not isinstance(layer, DictConfig):  # (a list's layer is a ListConfig)
        raise ConfigError(
            f"{path}: the top level must be a mapping of sections (data:, model:, loss:, train:, eval:, tracking:), "
            f"got {_yaml_kind(top)}"
        )
    if top:  # old keys (`RENAMED_KEYS`) moved to their new places, with a warning naming the file
        given = OmegaConf.to_container(layer, resolve=False)
        assert isinstance(given, dict)  # the container of a YAML mapping
        renamed = _renamed_layer(given, f" ({path})")
        if renamed != given:
            layer = OmegaConf.create(renamed)
    return layer


def _yaml_kind(value: Any) -> str:
    if isinstance(value, list):
        return f"a list of {len(value)} item{'s' if len(value) != 1 else ''}"
    return f"{type(value).__name__} {value!r}"[:80]


def load_config(path: str | Path | None = None, overrides: Sequence[str] = ()) -> JobConfig:
    """Schema defaults <- YAML file <- dotted overrides (``section.key=value``), validated.

    An error names the key and where its value came from: ``train.epochs: must be > 0, got 0 (configs/x.yaml)`` for
    the file, ``... (override train.epochs=0)`` for the command line (the first override that makes the config
    invalid); a file that is not YAML names its line. A key by its old name (`RENAMED_KEYS`) works, with a
    `RenamedKeyWarning` naming the new one."""
    layers: list[Any] = []
    where = f" ({path})" if path else ""
    if path is not None:
        layers.append(_file_layer(Path(path)))
    bad = [o for o in overrides if "=" not in o or not o.split("=", 1)[0].strip()]
    if bad:
        raise ConfigError(f"overrides must look like section.key=value, got {bad}")
    renamed = _renamed_overrides(overrides)  # (the override read, as written)
    overrides = [read for read, _ in renamed]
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
    shown = next((given for read, given in reversed(renamed) if read == culprit), None)  # as the user wrote it
    raise ConfigError(f"{error}{f' (override {shown})' if shown else where}") from error


def _renamed_overrides(overrides: Sequence[str]) -> list[tuple[str, str]]:
    """(the override with its key now, the override as written) of each override; an old key (`RENAMED_KEYS`)
    warns once, naming the new one; a dropped key is left out."""
    out: list[tuple[str, str]] = []
    for override in overrides:
        key, text = override.split("=", 1)
        new, old = renamed_key(key.strip())
        if old is None:
            out.append((override, override))
            continue
        _warn_renamed(old, new, f" (override {override})")
        if new is not None:
            out.append((f"{new}={text}", override))
    return out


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
    """``key=value`` overrides as one layer, values parsed as YAML, except that a choice is taken as written (YAML
    reads ``train.mixed_precision=no`` as false), and so is a value YAML reads as a number, boolean or date for a
    field that holds text (`holds_text`): a sweep's ``tracking.tags.trial_id=11087_00000`` stays that, not
    1108700000 (``007``, ``yes``, ``1e3``, ``2026-12-24`` likewise); ``null`` still reads as None."""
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
        value = OmegaConf.select(layer, key)
        if value is not None and not isinstance(value, str | DictConfig | ListConfig) and holds_text(JobConfig, key):
            OmegaConf.update(layer, key, text)  # YAML retyped the text
    return layer


def config_from_dict(d: dict[str, Any]) -> JobConfig:
    """A JobConfig from its ``to_dict()`` form (as stored in checkpoints and ``config.yaml``), validated against
    today's schema. Configs stored by earlier versions load to the same values: keys added since take their defaults,
    renamed ones (`RENAMED_KEYS`) are read by their new names, silently; one that does not fit says which key and what
    to do."""
    try:
        return _build([_renamed_layer(d, None)], " (stored config)")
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
    """{"train": {"optimizer": {"lr": 1e-4}}} -> {"train.optimizer.lr": 1e-4} (for MLflow params)."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and v and k != "weights":
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out
