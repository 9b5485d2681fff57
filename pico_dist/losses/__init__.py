"""PICO's loss terms (`pico_dist.losses.terms`), their weighted total (`pico_dist.losses.total`), and the config
section ``loss`` with the ablation presets (`pico_dist.losses.config`, re-exported here). The terms read the
network's outputs by their keys and units (`pico_dist.geometry.pose_encoding`); nothing here imports the network.
Importing the package, or its config, imports no torch: the config loads without the training stack.

Layer: losses/metrics. May import: choices, geometry.
"""

from pico_dist.losses.config import DECODER_TERMS, PRESETS, TERMS, LossConfig, LossPreset, ProjectionHull

__all__ = ["DECODER_TERMS", "PRESETS", "TERMS", "LossConfig", "LossPreset", "ProjectionHull"]
