"""PICO's loss terms, their registry, weights and the ablation presets."""

from pico_dist.losses.config import (
    DECODER_TERMS,
    PAPER_ROWS,
    PRESETS,
    REGISTRY,
    LossConfig,
    LossPreset,
    NonFiniteLossError,
    ProjectionHull,
    compute_losses,
    per_sample_losses,
)

__all__ = [
    "DECODER_TERMS",
    "PAPER_ROWS",
    "PRESETS",
    "REGISTRY",
    "LossConfig",
    "LossPreset",
    "NonFiniteLossError",
    "ProjectionHull",
    "compute_losses",
    "per_sample_losses",
]
