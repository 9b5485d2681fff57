"""Names that say what a run is: ``full-LND-resnet18-s0`` for a training (`run_name`), ``ablation [preset=rt,full ×
tool=LND × seed=0,1,2]`` for a sweep's parent run (`sweep_run_name`, given the search space in words:
`pico_dist.sweep.space.describe_space`). Pure functions of plain values."""

from __future__ import annotations

#: MLflow keeps run names up to this many characters.
MAX_RUN_NAME = 250


def run_name(preset: str, tool: str, encoder: str, seed: int) -> str:
    """``<preset>-<tool>-<encoder>-s<seed>``, e.g. ``full-LND-resnet18-s0``."""
    return f"{preset}-{tool}-{encoder}-s{seed}"


def sweep_run_name(name: str, described_space: str) -> str:
    """The sweep's parent run name: ``<name> [<described_space>]``, cut to `MAX_RUN_NAME` characters."""
    full = f"{name} [{described_space}]" if described_space else name
    return full if len(full) <= MAX_RUN_NAME else full[: MAX_RUN_NAME - 2] + "…]"
