"""Typed job config: YAML + dotted overrides, errors that name the key, the shipped configs, every key reachable as a
dotted key, choices from ``Literal`` types, configs stored by older versions."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any, get_args, get_origin

import pytest
import yaml
from omegaconf import OmegaConf

from pico_dist.choices import FieldValueError, check_choices, field_type, field_types, literal_values
from pico_dist.data.augment import AugmentConfig
from pico_dist.data.crop import CropConfig
from pico_dist.losses import PRESETS
from pico_dist.models.encoder import ENCODERS
from pico_dist.train.config import (
    ConfigError,
    Encoder,
    JobConfig,
    config_from_dict,
    flatten,
    load_config,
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
    assert (cfg.train.lr, cfg.train.patience, cfg.train.monitor, cfg.loss.preset) == (1e-4, 10, "val/loss", "full")
    assert cfg.data.val_fraction == 0.1 and cfg.data.margin_px == 30


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_configs_load_with_every_value_the_file_sets(path: Path) -> None:
    cfg = load_config(path)
    loaded = flatten(cfg.to_dict())
    in_file = flatten(yaml.safe_load(path.read_text()))
    assert in_file, path
    assert {k: loaded.get(k, "<missing>") for k in in_file} == in_file  # nothing dropped or coerced
    assert cfg.train.output_dir == f"runs/{path.stem}"


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_round_trip(path: Path, tmp_path) -> None:
    cfg = load_config(path, ["loss.weights.seg=2.5", "data.augment.roll_deg=10"])
    assert config_from_dict(cfg.to_dict()) == cfg
    assert config_from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg  # as a checkpoint stores it
    assert load_config(save_config(cfg, tmp_path / "config.yaml")) == cfg


def test_sections_are_the_codes_own_dataclasses() -> None:
    cfg = load_config(CONFIGS / "smoke.yaml")
    assert isinstance(cfg.data, CropConfig)  # the crop fields sit directly in data
    assert type(cfg.data).__module__ == "pico_dist.data.dataset"
    assert type(cfg.data.augment).__module__ == "pico_dist.data.augment"
    assert type(cfg.data.pseudo_depth).__module__ == "pico_dist.data.pseudo_depth"
    assert type(cfg.loss).__module__ == "pico_dist.losses.config"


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
        ("train.lr_schedule=cosine", "train.lr_schedule", "cosine"),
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
        "train.lr_schedule",
        "train.mixed_precision",
        "train.monitor_mode",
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
        load_config(None, ["train.lr_schedule=foo"])
    assert str(e.value) == (
        "train.lr_schedule: 'foo' is not one of ['none', 'cosine', 'step'] (override train.lr_schedule=foo)"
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


@pytest.mark.parametrize("name", ["default.json", "demo.json", "accuracy_config.yaml"])
def test_old_stored_configs_load_and_resolve_as_before(name: str) -> None:
    """ckpt["config"] and <output_dir>/config.yaml as 44c3f84 wrote them: same values, same loss and dataset."""
    old = _old(name)
    cfg = config_from_dict(old)
    if name.endswith(".yaml"):
        assert load_config(OLD / name) == cfg
    now = flatten(cfg.to_dict())
    assert {k: now[k] for k in flatten(old)} == flatten(old)  # every stored value kept; new keys only added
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
    old = flatten(_old("default.json"))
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


def test_a_stored_config_that_does_not_fit_says_what_to_do() -> None:
    old = _old("default.json")
    old["data"]["crop"] = {"image_size": 64}
    with pytest.raises(ConfigError) as e:
        config_from_dict(old)
    msg = str(e.value)
    assert msg.startswith("data.crop: Key 'crop' not in 'DataConfig' (stored config)")
    assert "written by a different pico_dist version" in msg and 'ckpt["config"]' in msg


def test_a_choice_on_the_command_line_is_taken_as_written(tmp_path) -> None:
    """YAML reads an unquoted ``no`` as false: ``train.mixed_precision=no`` still means "no"; in a file, the error
    says to quote it."""
    assert load_config(None, ["train.mixed_precision=no"]).train.mixed_precision == "no"
    path = tmp_path / "c.yaml"
    path.write_text("train:\n  mixed_precision: no\n")
    with pytest.raises(ConfigError, match=r"^train\.mixed_precision: False is not one of .* quote it"):
        load_config(path)
    path.write_text("train:\n  mixed_precision: 'no'\n")
    assert load_config(path).train.mixed_precision == "no"
