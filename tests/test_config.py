"""Typed job config: YAML + dotted overrides, errors that name the key, the shipped configs."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from pico_dist.train.config import ConfigError, config_from_dict, flatten, load_config, save_config

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def test_paper_config_holds_the_papers_settings() -> None:
    cfg = load_config(CONFIGS / "paper.yaml", ["data.root=/data/SurgRIPE", "data.tool=MBF"])
    assert (cfg.data.root, cfg.data.tool) == ("/data/SurgRIPE", "MBF")
    assert (cfg.model.encoder, cfg.data.image_size, cfg.train.batch_size, cfg.train.epochs) == ("resnet50", 224, 8, 50)
    assert (cfg.train.lr, cfg.train.patience, cfg.train.monitor, cfg.loss.preset) == (1e-4, 10, "val/loss", "full")
    assert cfg.data.val_fraction == 0.1 and cfg.data.margin_px == 30


@pytest.mark.parametrize("name", ["paper", "demo", "smoke"])
def test_shipped_configs_load_with_every_value_the_file_sets(name: str) -> None:
    path = CONFIGS / f"{name}.yaml"
    cfg = load_config(path)
    loaded = flatten(cfg.to_dict())
    in_file = flatten(yaml.safe_load(path.read_text()))
    assert in_file, path
    assert {k: loaded.get(k, "<missing>") for k in in_file} == in_file  # nothing dropped or coerced
    assert cfg.train.output_dir == f"runs/{name}"


def test_overrides_and_round_trip(tmp_path) -> None:
    cfg = load_config(CONFIGS / "smoke.yaml", ["loss.preset=rt+seg", "train.epochs=3", "loss.weights.seg=2.5"])
    assert cfg.loss.preset == "rt+seg" and cfg.train.epochs == 3
    assert cfg.loss.loss_config().weights == {"rotation": 1.0, "translation_xy": 1.0, "translation_z": 1.0, "seg": 2.5}
    saved = save_config(cfg, tmp_path / "config.yaml")
    assert load_config(saved) == cfg
    assert config_from_dict(cfg.to_dict()) == cfg
    assert flatten(cfg.to_dict())["train.epochs"] == 3


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("train.epochz=3", "train.epochz"),
        ("train.epochs=three", "train.epochs"),
        ("loss.preset=everything", "loss.preset"),
        ("loss.weights.sge=1", "loss.weights"),
        ("model.encoder=vgg16", "model.encoder"),
        ("data.image_size=100", "data.image_size"),
        ("nosection.key=1", "nosection"),
    ],
)
def test_bad_keys_and_types_name_the_key(override: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message.replace(".", r"\.")):
        load_config(CONFIGS / "smoke.yaml", [override])


def test_missing_file_and_malformed_override() -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load_config("configs/nope.yaml")
    with pytest.raises(ConfigError, match="section.key=value"):
        load_config(None, ["train.epochs"])
