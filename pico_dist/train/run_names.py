"""Names that say what a run is: ``full-LND-resnet18-s0`` for a training, ``ablation [preset=rt,full × tool=LND ×
seed=0,1,2]`` for a sweep's parent run. Pure functions of the config and the sweep's search space."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pico_dist.train.config import JobConfig

#: MLflow keeps run names up to this many characters.
MAX_RUN_NAME = 250


def run_name(preset: str, tool: str, encoder: str, seed: int) -> str:
    """``<preset>-<tool>-<encoder>-s<seed>``, e.g. ``full-LND-resnet18-s0``."""
    return f"{preset}-{tool}-{encoder}-s{seed}"


def default_run_name(cfg: JobConfig) -> str:
    """The run name of ``cfg``: ``tracking.run_name`` when set, else `run_name` of its preset, tool, encoder, seed."""
    if cfg.tracking.run_name:
        return cfg.tracking.run_name
    return run_name(cfg.loss.preset, cfg.data.tool, cfg.model.encoder, cfg.train.seed)


def _short(key: str) -> str:
    """The last part of a dotted key: ``loss.preset`` -> ``preset``."""
    return key.rsplit(".", 1)[-1]


def _number(x: Any) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def _is_grid(value: Any) -> bool:
    return isinstance(value, Mapping) and "grid_search" in value


def _is_sampled(value: Any) -> bool:
    """A Tune domain (``tune.choice``, ``tune.uniform``, ``tune.loguniform``, ``tune.randint``...), by duck type."""
    if isinstance(value, str | int | float | bool | Mapping) or value is None:
        return False
    return hasattr(value, "categories") or (hasattr(value, "lower") and hasattr(value, "upper"))


def describe_domain(value: Any) -> str:
    """One search-space entry in words: a Tune ``grid_search`` dict -> ``rt,full``; a sampled domain ->
    ``loguniform(0.1, 10)``, ``uniform(0, 1)``, ``choice(a,b)``; a constant as is."""
    if _is_grid(value):
        return ",".join(_number(v) for v in value["grid_search"])
    if _is_sampled(value) and hasattr(value, "categories"):
        return "choice(" + ",".join(_number(v) for v in value.categories) + ")"
    if _is_sampled(value):
        sampler = getattr(value, "sampler", None)
        sampler = type(getattr(sampler, "sampler", sampler)).__name__.lower()  # a quantized sampler wraps one
        kind = "loguniform" if "log" in sampler else "randint" if type(value).__name__ == "Integer" else "uniform"
        return f"{kind}({_number(value.lower)}, {_number(value.upper)})"
    return _number(value)


def describe_space(space: Mapping[str, Any]) -> str:
    """A search space in one line: ``preset=rt,full × tool=LND × seed=0,1``; keys sampled from the same domain are
    grouped, ``preset=full × 7 loss.weights.* ~ loguniform(0.1, 10)``."""
    parts: list[str] = []
    sampled: dict[str, list[str]] = {}
    for key, value in space.items():
        text = describe_domain(value)
        if _is_sampled(value):
            sampled.setdefault(text, []).append(key)
        else:
            parts.append(f"{_short(key)}={text}")
    for text, keys in sampled.items():
        prefix = keys[0].rsplit(".", 1)[0] if "." in keys[0] else ""
        if len(keys) > 1 and prefix and all(k.startswith(prefix + ".") for k in keys):
            parts.append(f"{len(keys)} {prefix}.* ~ {text}")
        else:
            parts.append(f"{','.join(_short(k) for k in keys)} ~ {text}")
    return " × ".join(parts)


def sweep_run_name(name: str, space: Mapping[str, Any]) -> str:
    """The sweep's parent run name: ``<name> [<describe_space>]``, cut to `MAX_RUN_NAME` characters."""
    described = describe_space(space)
    full = f"{name} [{described}]" if described else name
    return full if len(full) <= MAX_RUN_NAME else full[: MAX_RUN_NAME - 2] + "…]"
