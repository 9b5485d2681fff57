"""PICO's loss terms, their registry, weights and the ablation presets. The terms read the network's outputs by
their keys and units (`pico_dist.geometry.pose_encoding`); nothing here imports the network.

Layer: losses/metrics. May import: choices, geometry.
"""

from pico_dist.losses.config import (
    DECODER_TERMS,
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
    "PRESETS",
    "REGISTRY",
    "LossConfig",
    "LossPreset",
    "NonFiniteLossError",
    "ProjectionHull",
    "compute_losses",
    "per_sample_losses",
]
