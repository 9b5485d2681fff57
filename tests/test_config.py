"""Typed job config: YAML + dotted overrides, errors that name the key, the shipped configs, every key reachable as a
dotted key, choices from ``Literal`` types, configs stored by older versions."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import json
import textwrap
import warnings
from pathlib import Path
from typing import Any, get_args, get_origin

import pytest
import yaml
from omegaconf import OmegaConf

from pico_dist.choices import FieldValueError, check_choices, field_type, field_types, literal_values
from pico_dist.data.config import AugmentConfig, CropConfig, DataConfig
from pico_dist.losses import PRESETS
from pico_dist.models.encoder import ENCODERS
from pico_dist.train.config import (
    RENAMED_KEYS,
    ConfigError,
    Encoder,
    JobConfig,
    OptimizerSection,
    RenamedKeyWarning,
    ScheduleSection,
    TrainSection,
    config_from_dict,
    flatten,
    load_config,
    renamed_key,
    save_config,
)

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
SHIPPED = sorted(CONFIGS.glob("*.yaml"))
#: Written by the code at 44c3f84, before the config sections became the code's own dataclasses.
OLD = Path(__file__).resolve().parent / "data" / "old_configs"


def leaves(cls: type = JobConfig, prefix: str = "") -> list[tuple[str, Any]]:
    """(dotted key, type) of every leaf of the schema; ``loss.weights`` is a dict of per-term leaves."""
    out = []
    for name, tp in field_types(cls).items():
        if dataclasses.is_dataclass(tp):
            out += leaves(tp, f"{prefix}{name}.")
        else:
            out.append((f"{prefix}{name}", tp))
    return out


# dicts of leaves: loss.weights (per-term weights) and tracking.tags (free-form run tags), tested on their own
LEAVES = [(k, tp) for k, tp in leaves() if k not in ("loss.weights", "tracking.tags")]
CHOICE_KEYS = [(k, literal_values(tp)) for k, tp in LEAVES if literal_values(tp) is not None]


def test_paper_config_holds_the_papers_settings() -> None:
    cfg = load_config(CONFIGS / "paper.yaml", ["data.root=/data/SurgRIPE", "data.tool=MBF"])
    assert (cfg.data.root, cfg.data.tool) == ("/data/SurgRIPE", "MBF")
    assert (cfg.model.encoder, cfg.data.image_size, cfg.train.batch_size, cfg.train.epochs) == ("resnet50", 224, 8, 50)
    stopping = cfg.train.early_stopping
    assert (cfg.train.optimizer.lr, stopping.patience, stopping.monitor, stopping.mode) == (1e-4, 10, "val/loss", "min")
    assert cfg.loss.preset == "full"
    assert cfg.data.val_fraction == 0.1 and cfg.data.margin_px == 30


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_configs_load_with_every_value_the_file_sets(path: Path) -> None:
    cfg = load_config(path)
    loaded = flatten(cfg.to_dict())
    in_file = flatten(yaml.safe_load(path.read_text()))
    assert in_file, path
    assert {k: loaded.get(k, "<missing>") for k in in_file} == in_file  # nothing dropped or coerced
    assert cfg.train.output.dir == f"runs/{path.stem}"


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_round_trip(path: Path, tmp_path) -> None:
    cfg = load_config(path, ["loss.weights.seg=2.5", "data.augment.roll_deg=10"])
    assert config_from_dict(cfg.to_dict()) == cfg
    assert config_from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg  # as a checkpoint stores it
    assert load_config(save_config(cfg, tmp_path / "config.yaml")) == cfg


def test_sections_are_the_codes_own_dataclasses() -> None:
    cfg = load_config(CONFIGS / "smoke.yaml")
    assert isinstance(cfg.data, CropConfig)  # the crop fields sit directly in data
    from pico_dist.data import augment, dataset, pseudo_depth
    from pico_dist.losses import total

    # defined once (the torch-free config modules), and the very classes the code that reads them takes
    assert type(cfg.data).__module__ == "pico_dist.data.config" and dataset.DataConfig is type(cfg.data)
    assert augment.AugmentConfig is type(cfg.data.augment) and pseudo_depth.PseudoDepthConfig is type(
        cfg.data.pseudo_depth
    )
    assert type(cfg.loss).__module__ == "pico_dist.losses.config" and total.LossConfig is type(cfg.loss)


def test_overrides_and_resolved_loss_weights() -> None:
    cfg = load_config(CONFIGS / "smoke.yaml", ["loss.preset=rt+seg", "train.epochs=3", "loss.weights.seg=2.5"])
    assert cfg.loss.preset == "rt+seg" and cfg.train.epochs == 3 and cfg.loss.weights == {"seg": 2.5}
    assert cfg.loss.resolved_weights == {"rotation": 1.0, "translation_xy": 1.0, "translation_z": 1.0, "seg": 2.5}
    assert flatten(cfg.to_dict())["train.epochs"] == 3
    # weights from the file (accuracy.yaml: rotation 3) and the command line combine; the preset fills the rest
    cfg = load_config(CONFIGS / "accuracy.yaml", ["loss.weights.projection=0", "loss.preset=full"])
    assert cfg.loss.weights == {"rotation": 3.0, "projection": 0.0}
    assert cfg.loss.resolved_weights == {**PRESETS["full"], "rotation": 3.0, "projection": 0.0}
    assert set(cfg.loss.active) == set(PRESETS["full"]) - {"projection"}


@pytest.mark.parametrize(
    ("override", "key", "value"),
    [
        ("data.square=true", "data.square", True),
        ("data.augment.roll_deg=15", "data.augment.roll_deg", 15.0),
        ("data.augment.brightness=0.1", "data.augment.brightness", 0.1),
        ("data.pseudo_depth.fill_iterations=3", "data.pseudo_depth.fill_iterations", 3),
        ("data.pseudo_depth.n_points=2000", "data.pseudo_depth.n_points", 2000),
        ("model.rotation=6d", "model.rotation", "6d"),
        ("loss.weights.rotation=3", "loss.weights.rotation", 3.0),
        ("tracking.tags.sweep_id=abc", "tracking.tags.sweep_id", "abc"),
        ("loss.soft_sigma_px=2", "loss.soft_sigma_px", 2.0),
        ("train.schedule.name=cosine", "train.schedule.name", "cosine"),
        ("train.early_stopping.mode=max", "train.early_stopping.mode", "max"),
        ("eval.splits=[TEST_OCC]", "eval.splits", ["TEST_OCC"]),
        ("tracking.run_name=a", "tracking.run_name", "a"),
    ],
)
def test_a_nested_key_of_each_section_overrides(override: str, key: str, value: Any) -> None:
    cfg = load_config(CONFIGS / "demo.yaml", [override])
    assert OmegaConf.select(OmegaConf.structured(cfg), key) == value


SHARES = {"data.augment.occlusion_min", "data.augment.occlusion_max"}


def _another_value(key: str, tp: Any) -> Any:
    """A valid value of type ``tp`` that differs from the default where the type allows one."""
    default = OmegaConf.select(OmegaConf.structured(JobConfig), key)
    allowed = literal_values(tp)
    if allowed is not None:
        return next((v for v in allowed if v != default), default)
    if get_origin(tp) is list:
        return ["TEST_OCC"]  # eval.splits
    base = next((a for a in (get_args(tp) or (tp,)) if a is not type(None)), tp)
    if base is bool:
        return not default
    if base is int:
        return (default or 0) + 32  # data.image_size stays a multiple of 32
    if base is float:  # shares bounded to (0, 1), min <= max: halved instead
        return default / 2 if key in SHARES else (default or 0.0) + 0.5
    assert base is str, (key, tp)
    return f"{default or ''}x"


@pytest.mark.parametrize(("key", "tp"), LEAVES, ids=[k for k, _ in LEAVES])
def test_every_key_is_reachable_as_a_dotted_override(key: str, tp: Any) -> None:
    """Sweeps name their search spaces by dotted keys: each leaf of the schema takes an override."""
    value = _another_value(key, tp)
    if isinstance(value, bool):
        text = str(value).lower()
    elif isinstance(value, list):
        text = f"[{','.join(value)}]"
    else:
        text = str(value)
    cfg = load_config(None, [f"{key}={text}"])
    assert OmegaConf.select(OmegaConf.structured(cfg), key) == value


def test_the_schema_covers_the_new_sections() -> None:
    keys = {k for k, _ in LEAVES}
    assert {"data.pseudo_depth.fill_iterations", "data.augment.noise_std", "data.model_points_seed"} <= keys
    assert {k for k, _ in CHOICE_KEYS} >= {
        "model.encoder",
        "model.rotation",
        "model.rotation_init",
        "train.schedule.name",
        "train.precision.mixed_precision",
        "train.early_stopping.mode",
        "eval.box_source",
        "eval.checkpoint",
        "loss.preset",
        "loss.projection_hull",
    }
    assert get_args(Encoder) == tuple(ENCODERS)


@pytest.mark.parametrize(("key", "allowed"), CHOICE_KEYS, ids=[k for k, _ in CHOICE_KEYS])
def test_a_bad_choice_names_the_key_and_the_allowed_values(key: str, allowed: tuple) -> None:
    with pytest.raises(ConfigError) as e:
        load_config(CONFIGS / "smoke.yaml", [f"{key}=foo"])
    assert str(e.value).startswith(f"{key}: 'foo' is not one of {list(allowed)}")


def test_the_lr_schedule_message() -> None:
    with pytest.raises(ConfigError) as e:
        load_config(None, ["train.schedule.name=foo"])
    assert str(e.value) == (
        "train.schedule.name: 'foo' is not one of ['none', 'cosine', 'step'] (override train.schedule.name=foo)"
    )
    with pytest.raises(ConfigError, match=r"^loss\.preset: 'x' is not one of \['rt', 'rt\+seg'"):
        load_config(None, ["loss.preset=x"])  # in a YAML file as on the command line
    with pytest.raises(ConfigError, match=r"^data\.augment\.bogus: Key 'bogus' not in 'AugmentConfig'"):
        load_config(None, ["data.augment.bogus=1"])


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("train.epochz=3", "train.epochz"),
        ("train.epochs=three", "train.epochs"),
        ("loss.preset=everything", "loss.preset"),
        ("loss.weights.sge=1", r"loss.weights: unknown loss term(s) ['sge']"),
        ("loss.weights.seg=-1", "loss.weights: loss weights must be >= 0"),
        ("model.encoder=vgg16", "model.encoder"),
        ("data.image_size=100", "data.image_size"),
        ("data.pseudo_depth.seeds=1", "data.pseudo_depth.seeds"),
        ("nosection.key=1", "nosection"),
    ],
)
def test_bad_keys_and_types_name_the_key(override: str, message: str) -> None:
    with pytest.raises(ConfigError) as e:
        load_config(CONFIGS / "smoke.yaml", [override])
    assert str(e.value).startswith(message)


def test_missing_file_and_malformed_override() -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load_config("configs/nope.yaml")
    with pytest.raises(ConfigError, match="section.key=value"):
        load_config(None, ["train.epochs"])


def test_check_choices_on_dataclasses_built_in_code() -> None:
    @dataclasses.dataclass
    class Section:
        mode: Encoder | None = None

    check_choices(Section())
    check_choices(Section("resnet18"))
    with pytest.raises(FieldValueError, match=r"mode: 'vgg' is not one of \['resnet18', 'resnet34', 'resnet50'\]"):
        check_choices(Section("vgg"))  # type: ignore[arg-type]
    assert field_type(JobConfig, "data.augment.roll_deg") is float and field_type(JobConfig, "data.nope") is None


# ---------------------------------------------------------------- configs stored by the code before this schema


def _old(name: str) -> dict:
    path = OLD / name
    return json.loads(path.read_text()) if path.suffix == ".json" else yaml.safe_load(path.read_text())


def _renamed(flat: dict[str, Any]) -> dict[str, Any]:
    """Flattened old keys by their names now (`RENAMED_KEYS`; the dropped ones left out)."""
    out = {}
    for key, value in flat.items():
        new, _ = renamed_key(key)
        if new is not None:
            out[new] = value
    return out


#: ``train`` of the defaults as 44c3f84 stored them, by today's keys (train.log_every_steps, which nothing read, is
#: gone): what every fixture's train section loads to, with the fixture's own values in `OLD_TRAIN`.
DEFAULT_TRAIN = {
    "train.epochs": 50,
    "train.batch_size": 8,
    "train.grad_accum_steps": 1,
    "train.seed": 0,
    "train.sync_batchnorm": False,
    "train.max_steps_per_epoch": None,
    "train.optimizer.lr": 1e-4,
    "train.optimizer.weight_decay": 0.0,
    "train.optimizer.clip_grad_norm": None,
    "train.schedule.name": "none",
    "train.schedule.step_epochs": 20,
    "train.schedule.gamma": 0.1,
    "train.schedule.warmup_epochs": 0,
    "train.precision.mixed_precision": "auto",
    "train.precision.channels_last": False,
    "train.early_stopping.monitor": "val/loss",
    "train.early_stopping.mode": "min",
    "train.early_stopping.patience": 10,
    "train.early_stopping.min_delta": 0.0,
    "train.output.dir": "runs/pico",
    "train.output.resume": "none",
}
OLD_TRAIN = {
    "default.json": DEFAULT_TRAIN,
    "demo.json": {
        **DEFAULT_TRAIN,
        "train.epochs": 8,
        "train.optimizer.lr": 0.001,
        "train.schedule.name": "cosine",
        "train.output.dir": "runs/demo",
    },
    "accuracy_config.yaml": {
        **DEFAULT_TRAIN,
        "train.epochs": 16,
        "train.optimizer.lr": 0.001,
        "train.schedule.name": "step",
        "train.precision.mixed_precision": "bf16",
        "train.precision.channels_last": True,
        "train.output.dir": "runs/accuracy",
    },
}


@pytest.mark.parametrize("name", ["default.json", "demo.json", "accuracy_config.yaml"])
def test_old_stored_configs_load_and_resolve_as_before(name: str) -> None:
    """ckpt["config"] and <output_dir>/config.yaml as 44c3f84 wrote them: same values (the old train keys read by
    their new names, silently), same loss and dataset."""
    old = _old(name)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RenamedKeyWarning)  # a stored config is read as it is: nothing to fix
        cfg = config_from_dict(old)
    assert old == _old(name)  # the caller's dict is not changed
    if name.endswith(".yaml"):
        with warnings.catch_warnings(record=True) as caught:  # as a YAML file, each old key warns
            warnings.simplefilter("always")
            assert load_config(OLD / name) == cfg
        lr = f"train.lr: an old key, read as train.optimizer.lr ({OLD / name}); write train.optimizer.lr"
        assert lr in [str(w.message) for w in caught] and len(caught) == 16
    now = flatten(cfg.to_dict())
    assert {k: v for k, v in now.items() if k.startswith("train.")} == OLD_TRAIN[name]
    stored = _renamed(flatten(old))
    assert {k: now[k] for k in stored} == stored  # every stored value kept; new keys only added
    resolved = json.loads((OLD / "resolved.json").read_text())[name]
    loss = dataclasses.asdict(cfg.loss)
    loss.pop("preset")
    loss["weights"] = cfg.loss.resolved_weights
    assert loss == resolved["loss_config"]
    d, want = cfg.data, resolved["dataset_config"]
    augment = dataclasses.asdict(d.augment)
    added = {k: v for k, v in augment.items() if k not in want["augment"]}  # keys added since: at their defaults
    assert added == {k: getattr(AugmentConfig(), k) for k in added}
    assert {
        "crop": {f.name: getattr(d, f.name) for f in dataclasses.fields(CropConfig)},
        "augment": {k: augment[k] for k in want["augment"]},
        "pseudo_depth": dataclasses.asdict(d.pseudo_depth),
        "n_model_points": d.n_model_points,
        "model_points_seed": d.model_points_seed,
    } == want


def test_defaults_unchanged() -> None:
    old = _renamed(flatten(_old("default.json")))
    now = flatten(JobConfig().to_dict())
    changed = {"eval.box_source": "detector"}  # the paper's test-time protocol; mask boxes evaluated beside it
    assert {k: now[k] for k in old} == {**old, **changed}
    assert set(now) - set(old) == {
        "data.model_points_seed",
        *(f"data.augment.{k}" for k in ("brightness", "contrast", "saturation", "hue", "noise_std")),
        "data.augment.blur_probability",
        *(f"data.augment.{k}" for k in ("occlusion_probability", "occlusion_min", "occlusion_max")),
        *(f"data.pseudo_depth.{k}" for k in ("n_points", "fill_iterations", "support_kernel_px", "seed")),
        *(f"data.frame_cache.{k}" for k in ("enabled", "context")),
        "tracking.parent_run_id",
        "tracking.tags",
        *(f"tracking.{k}" for k in ("system_metrics", "system_metrics_interval_s")),
        *(f"tracking.{k}" for k in ("pose_images_every", "pose_images_count")),
        "eval.detector",
    }


# ---------------------------------------------------------------- old key names (RENAMED_KEYS)

RENAMED = [(old, new) for old, new in RENAMED_KEYS.items() if new is not None]


def test_the_renamed_keys_name_keys_of_the_schema() -> None:
    keys = {k for k, _ in leaves()}
    assert not set(RENAMED_KEYS) & keys  # an old name is no key now
    assert {new for _, new in RENAMED} <= keys
    assert len({new for _, new in RENAMED}) == len(RENAMED)
    assert {k for k in flatten(_old("default.json")) if k.startswith("train.")} - keys == set(RENAMED_KEYS)
    assert renamed_key("train.lr") == ("train.optimizer.lr", "train.lr")
    assert renamed_key("train.lr_schedules") == ("train.lr_schedules", None)  # not a prefix match
    assert renamed_key("train.log_every_steps") == (None, "train.log_every_steps")


@pytest.mark.parametrize(("old", "new"), RENAMED, ids=[old for old, _ in RENAMED])
def test_an_old_override_key_works_and_warns_once_naming_the_new_one(old: str, new: str) -> None:
    value = _another_value(new, field_type(JobConfig, new))
    text = str(value).lower() if isinstance(value, bool) else str(value)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cfg = load_config(CONFIGS / "smoke.yaml", [f"{old}={text}"])
    assert cfg == load_config(CONFIGS / "smoke.yaml", [f"{new}={text}"])
    assert OmegaConf.select(OmegaConf.structured(cfg), new) == value
    renamed = [str(w.message) for w in caught if issubclass(w.category, RenamedKeyWarning)]
    assert renamed == [f"{old}: an old key, read as {new} (override {old}={text}); write {new}"]


def test_old_keys_in_a_yaml_file_load_as_the_new_ones_with_a_warning_each(tmp_path) -> None:
    path = tmp_path / "old.yaml"
    path.write_text(
        "train:\n  lr: 0.003\n  lr_schedule: step\n  lr_gamma: 0.5\n  patience: 4\n  monitor_mode: max\n"
        "  mixed_precision: 'no'\n  output_dir: runs/old\n  resume: auto\n  log_every_steps: 1\n  epochs: 3\n"
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cfg = load_config(path)
    messages = [str(w.message) for w in caught if issubclass(w.category, RenamedKeyWarning)]
    assert len(messages) == 9 and all(f"({path})" in m for m in messages)
    assert f"train.log_every_steps: an old key that never had an effect (metrics are logged once per epoch), ignored " \
        f"({path}); remove it" in messages  # fmt: skip
    t = cfg.train
    assert (t.epochs, t.optimizer.lr, t.schedule.name, t.schedule.gamma) == (3, 0.003, "step", 0.5)
    assert (t.early_stopping.patience, t.early_stopping.mode, t.precision.mixed_precision) == (4, "max", "no")
    assert (t.output.dir, t.output.resume) == ("runs/old", "auto")
    assert config_from_dict(yaml.safe_load(path.read_text())) == cfg  # the same file as a stored config


def test_an_old_key_beside_its_new_name_in_one_file_is_an_error(tmp_path) -> None:
    path = tmp_path / "both.yaml"
    path.write_text("train:\n  lr: 0.003\n  optimizer:\n    lr: 0.001\n")
    with pytest.warns(RenamedKeyWarning), pytest.raises(ConfigError) as e:
        load_config(path)
    assert str(e.value) == (
        f"train.lr: the old name of train.optimizer.lr, which is set too; keep train.optimizer.lr ({path})"
    )
    # on the command line the later override wins, as for any key set twice
    with pytest.warns(RenamedKeyWarning):
        assert load_config(None, ["train.lr=0.003", "train.optimizer.lr=0.001"]).train.optimizer.lr == 0.001
        assert load_config(None, ["train.optimizer.lr=0.001", "train.lr=0.003"]).train.optimizer.lr == 0.003


def test_an_old_override_key_that_fails_names_the_new_key_and_the_override_as_written() -> None:
    with pytest.warns(RenamedKeyWarning), pytest.raises(ConfigError) as e:
        load_config(CONFIGS / "smoke.yaml", ["train.lr=-1"])
    assert str(e.value) == "train.optimizer.lr: must be >= 0, got -1.0 (override train.lr=-1)"
    with pytest.warns(RenamedKeyWarning), pytest.raises(ConfigError) as e:
        load_config(None, ["train.lr_schedule=foo"])
    assert str(e.value) == (
        "train.schedule.name: 'foo' is not one of ['none', 'cosine', 'step'] (override train.lr_schedule=foo)"
    )
    with pytest.warns(RenamedKeyWarning):  # a choice is taken as written under its old name too
        assert load_config(None, ["train.mixed_precision=no"]).train.precision.mixed_precision == "no"


def test_the_dropped_key_is_ignored_with_a_warning_and_unknown_keys_still_fail() -> None:
    with pytest.warns(RenamedKeyWarning, match=r"^train\.log_every_steps: an old key that never had an effect"):
        assert load_config(CONFIGS / "smoke.yaml", ["train.log_every_steps=5"]) == load_config(CONFIGS / "smoke.yaml")
    for override, message in [
        ("train.epochz=3", "train.epochz: Key 'epochz' not in 'TrainSection'"),
        ("train.lr_schedules=step", "train.lr_schedules: Key 'lr_schedules' not in 'TrainSection'"),
        ("train.optimizer.momentum=0.9", "train.optimizer.momentum: Key 'momentum' not in 'OptimizerSection'"),
    ]:
        with warnings.catch_warnings():
            warnings.simplefilter("error", RenamedKeyWarning)
            with pytest.raises(ConfigError) as e:
                load_config(CONFIGS / "smoke.yaml", [override])
        assert str(e.value).startswith(message) and str(e.value).endswith(f"(override {override})")


# ---------------------------------------------------------------- sections: frozen, documented, self-validating


def _sections(cls: type = JobConfig) -> list[type]:
    out = [cls]
    for tp in field_types(cls).values():
        if dataclasses.is_dataclass(tp):
            out += _sections(tp)
    return out


SECTIONS = _sections()


@pytest.mark.parametrize("cls", SECTIONS, ids=lambda c: c.__name__)
def test_every_section_is_frozen_and_every_field_documented(cls: type) -> None:
    assert cls.__dataclass_params__.frozen  # type: ignore[attr-defined]
    instance = cls()
    name = dataclasses.fields(cls)[0].name
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(instance, name, getattr(instance, name))
    documented: set[str] = set()
    for klass in cls.__mro__:
        if not dataclasses.is_dataclass(klass):
            continue
        (node,) = ast.parse(textwrap.dedent(inspect.getsource(klass))).body
        body = node.body  # type: ignore[attr-defined]
        for stmt, after in zip(body, body[1:], strict=False):
            if isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name):
                if isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant):
                    documented.add(stmt.target.id)
    assert {f.name for f in dataclasses.fields(cls)} - documented == set()


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("train.epochs=0", "train.epochs: must be > 0, got 0"),
        ("train.grad_accum_steps=0", "train.grad_accum_steps: must be > 0, got 0"),
        ("train.max_steps_per_epoch=0", "train.max_steps_per_epoch: must be >= 1 (or null: every batch), got 0"),
        ("train.optimizer.lr=-0.1", "train.optimizer.lr: must be >= 0, got -0.1"),
        ("train.optimizer.weight_decay=-1", "train.optimizer.weight_decay: must be >= 0, got -1.0"),
        ("train.optimizer.clip_grad_norm=-1", "train.optimizer.clip_grad_norm: must be >= 0 (null or 0: no clipping)"),
        ("train.schedule.step_epochs=0", "train.schedule.step_epochs: must be >= 1, got 0"),
        ("train.schedule.gamma=0", "train.schedule.gamma: must be > 0, got 0.0"),
        ("train.schedule.warmup_epochs=-1", "train.schedule.warmup_epochs: must be >= 0 (0: no warm-up), got -1"),
        ("train.early_stopping.patience=0", "train.early_stopping.patience: must be >= 1, got 0"),
        ("train.early_stopping.min_delta=-1", "train.early_stopping.min_delta: must be >= 0, got -1.0"),
        ("train.early_stopping.monitor=''", "train.early_stopping.monitor: is empty; name a logged value"),
        ("train.output.dir=''", "train.output.dir: is empty; name the run folder"),
        ("eval.batch_size=0", "eval.batch_size: must be > 0, got 0"),
        ("eval.splits=[]", "eval.splits: is empty; name the splits to evaluate (e.g. [TEST, TEST_OCC]) or set"),
        ("data.image_size=0", "data.image_size: must be > 0, got 0"),
        ("data.image_size=100", "data.image_size: must be a multiple of 32 (the encoder's stride), got 100"),
        ("data.val_fraction=1", "data.val_fraction: must be in [0, 1), got 1.0"),
        ("data.num_workers=-1", "data.num_workers: must be >= 0 (0: load in the main process), got -1"),
        ("data.n_model_points=0", "data.n_model_points: must be > 0, got 0"),
        ("tracking.pose_images_every=-1", "tracking.pose_images_every: must be >= 0 (0: never), got -1"),
        ("tracking.pose_images_count=0", "tracking.pose_images_count: must be > 0, got 0"),
        ("tracking.system_metrics_interval_s=0", "tracking.system_metrics_interval_s: must be > 0, got 0.0"),
    ],
)
def test_each_section_checks_its_own_fields(override: str, message: str) -> None:
    with pytest.raises(ConfigError) as e:
        load_config(CONFIGS / "smoke.yaml", [override])
    assert str(e.value).startswith(message) and str(e.value).endswith(f"(override {override})")


def test_sections_built_in_code_check_their_fields_too() -> None:
    with pytest.raises(FieldValueError, match=r"^lr: must be >= 0, got -1$"):
        OptimizerSection(lr=-1)
    with pytest.raises(FieldValueError, match=r"^name: 'linear' is not one of \['none', 'cosine', 'step'\]$"):
        ScheduleSection(name="linear")  # type: ignore[arg-type]
    with pytest.raises(FieldValueError, match=r"^epochs: must be > 0, got 0$"):
        TrainSection(epochs=0)
    with pytest.raises(FieldValueError, match=r"^image_size: must be a multiple of 32"):
        DataConfig(image_size=100)
    changed = dataclasses.replace(JobConfig().train, optimizer=OptimizerSection(lr=0.5))  # the way to change one
    assert changed.optimizer.lr == 0.5 and JobConfig().train.optimizer.lr == 1e-4


def test_a_stored_config_that_does_not_fit_says_what_to_do() -> None:
    old = _old("default.json")
    old["data"]["crop"] = {"image_size": 64}
    with pytest.raises(ConfigError) as e:
        config_from_dict(old)
    msg = str(e.value)
    assert msg.startswith("data.crop: Key 'crop' not in 'DataConfig' (stored config)")
    assert "written by a different pico_dist version" in msg and 'ckpt["config"]' in msg


def test_a_choice_on_the_command_line_is_taken_as_written(tmp_path) -> None:
    """YAML reads an unquoted ``no`` as false: ``train.precision.mixed_precision=no`` still means "no"; in a file,
    the error says to quote it."""
    assert load_config(None, ["train.precision.mixed_precision=no"]).train.precision.mixed_precision == "no"
    path = tmp_path / "c.yaml"
    path.write_text("train:\n  precision:\n    mixed_precision: no\n")
    with pytest.raises(ConfigError, match=r"^train\.precision\.mixed_precision: False is not one of .* quote it"):
        load_config(path)
    path.write_text("train:\n  precision:\n    mixed_precision: 'no'\n")
    assert load_config(path).train.precision.mixed_precision == "no"


@pytest.mark.parametrize(
    "override, read",
    [
        ("tracking.tags.trial_id=11087_00000", lambda c: c.tracking.tags["trial_id"]),  # a Tune trial id, all digits
        ("tracking.run_name=007", lambda c: c.tracking.run_name),
        ("tracking.experiment=2026-12-24", lambda c: c.tracking.experiment),
        ("tracking.tags.reviewed=yes", lambda c: c.tracking.tags["reviewed"]),
        ("tracking.run_name=1e3", lambda c: c.tracking.run_name),
    ],
    ids=["trial-id", "leading-zeros", "date", "yes", "exponent"],
)
def test_a_string_on_the_command_line_is_taken_as_written(override: str, read) -> None:
    """YAML reads ``11087_00000`` as the integer 1108700000 (and ``007``, ``yes``, a date, ``1e3`` as numbers, a
    boolean, a date): a field that holds a string gets the text as written; numbers and null still parse."""
    assert read(load_config(None, [override])) == override.split("=", 1)[1]
    cfg = load_config(None, ["tracking.run_name=null", "train.epochs=3", "train.optimizer.lr=1e-3"])
    assert cfg.tracking.run_name is None and cfg.train.epochs == 3 and cfg.train.optimizer.lr == pytest.approx(1e-3)
