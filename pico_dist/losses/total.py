"""The total loss of PICO: each active term of a `LossConfig` (`REGISTRY`, the functions of
`pico_dist.losses.terms`) with its options, weighted and summed.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

import torch
from torch import Tensor

from pico_dist.losses import terms
from pico_dist.losses.config import LossConfig

#: name -> term(out, batch, **options). "projection" is the paper's hull term; "projection_soft" the differentiable one.
REGISTRY: dict[str, Callable[..., Tensor]] = {
    "seg": terms.loss_seg,
    "depth": terms.loss_depth,
    "projection": terms.loss_projection,
    "projection_soft": terms.loss_projection_soft,
    "points": terms.loss_points,
    "rotation": terms.loss_rotation,
    "translation_xy": terms.loss_translation_xy,
    "translation_z": terms.loss_translation_z,
}


class NonFiniteLossError(FloatingPointError):
    """A loss term is NaN or infinite; the message names the terms."""


def loss_term(config: LossConfig, name: str) -> Callable[[dict, dict], Tensor]:
    """Term ``name`` as ``term(out, batch) -> (B,)``, its options (`LossConfig.term_options`) bound."""
    return partial(REGISTRY[name], **config.term_options(name))


def per_sample_losses(out: dict, batch: dict, config: LossConfig) -> dict[str, Tensor]:
    """{term: unweighted per-sample loss (B,)} over the active terms (outputs cast to float32 first)."""
    out = {k: v.float() for k, v in out.items()}
    return {name: loss_term(config, name)(out, batch) for name in config.active}


def compute_losses(out: dict, batch: dict, config: LossConfig) -> tuple[Tensor, dict[str, Tensor]]:
    """(weighted total, {term: unweighted batch mean}) over the active terms; raises NonFiniteLossError on NaN/inf."""
    values = {name: v.mean() for name, v in per_sample_losses(out, batch, config).items()}
    bad = [k for k, v in values.items() if not torch.isfinite(v.detach()).all()]
    if bad:
        raise NonFiniteLossError(
            f"non-finite loss term(s): {', '.join(f'{k}={values[k].item()}' for k in bad)} (batch names: "
            f"{list(batch.get('name', []))[:8]})"
        )
    weights = config.resolved_weights
    weighted = [weights[k] * v for k, v in values.items()]
    if not weighted:
        raise ValueError("no active loss term: every weight is 0")
    total = sum(weighted[1:], start=weighted[0])
    return total, values
