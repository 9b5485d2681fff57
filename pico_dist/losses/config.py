"""Loss configuration: a set of weighted terms from the registry, and the presets of the paper's Table 2."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import Literal

import torch
from torch import Tensor

from pico_dist.choices import FieldValueError, check_choices
from pico_dist.losses import terms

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

#: Terms that read the decoder's outputs (seg logits or depth).
DECODER_TERMS = frozenset({"seg", "depth", "projection", "projection_soft"})

#: The presets of the paper's Table 2 (and full-soft): exactly the keys of `PRESETS` (tested).
LossPreset = Literal["rt", "rt+seg", "rt+depth", "rt+seg+depth", "full", "full-soft"]
#: The hull of the projection term.
ProjectionHull = Literal["concave", "convex"]

_RT = {"rotation": 1.0, "translation_xy": 1.0, "translation_z": 1.0}
PRESETS: dict[LossPreset, dict[str, float]] = {
    "rt": dict(_RT),
    "rt+seg": {**_RT, "seg": 1.0},
    "rt+depth": {**_RT, "depth": 1.0},
    "rt+seg+depth": {**_RT, "seg": 1.0, "depth": 1.0},
    "full": {**_RT, "seg": 1.0, "depth": 1.0, "points": 1.0, "projection": 1.0},
    "full-soft": {**_RT, "seg": 1.0, "depth": 1.0, "points": 1.0, "projection_soft": 1.0},
}


class NonFiniteLossError(FloatingPointError):
    """A loss term is NaN or infinite; the message names the terms."""


@dataclass(frozen=True)
class LossConfig:
    """The config section ``loss``: a preset of weighted terms, per-term weight overrides (``weights``, e.g.
    ``loss.weights.seg=2``; 0 turns a preset's term off, a weight for a term the preset lacks adds it) and the
    options of the terms that have any. The weights the loss uses are `resolved_weights` (preset, then overrides)."""

    preset: LossPreset = "full"
    """A preset of weighted terms: the rows of the paper's Table 2 (rt, rt+seg, rt+depth, rt+seg+depth, full) and
    full-soft (full with the differentiable projection term)."""
    weights: dict[str, float] = field(default_factory=dict)
    """Per-term weight overrides by term name (`loss.weights.seg=2`): 0 turns a preset's term off, a weight for a
    term the preset lacks adds it."""
    depth_si_lambda: float = 1.0
    """λ of the depth term, mean(d²) − λ·mean(d)² over log-depth errors d: 1.0 is scale invariant, 0 the mean
    squared log error."""
    projection_hull: ProjectionHull = "concave"
    """Hull of the projected model points in the projection term: concave (the paper) or convex."""
    projection_hull_ratio: float = 0.3
    """Concavity of the concave hull (shapely's ratio: 0 most concave, 1 the convex hull)."""
    projection_hull_points: int = 256
    """Projected model points the hull is built from."""
    soft_points: int = 512
    """projection_soft: projected points splatted into the soft silhouette."""
    soft_grid_px: int = 56
    """projection_soft: about this many pixels a side of the grid the soft silhouette is drawn on (the crop
    pooled by ``image_size // soft_grid_px``)."""
    soft_sigma_px: float = 1.0
    """projection_soft: Gaussian width of each splatted point, in grid pixels."""

    def __post_init__(self) -> None:
        check_choices(self)
        unknown = sorted(set(self.weights) - set(REGISTRY))
        if unknown:
            raise FieldValueError("weights", f"unknown loss term(s) {unknown}; known: {sorted(REGISTRY)}")
        bad = {k: w for k, w in self.weights.items() if not (w >= 0)}
        if bad:
            raise FieldValueError("weights", f"loss weights must be >= 0, got {bad}")

    @property
    def resolved_weights(self) -> dict[str, float]:
        """{term: weight}: the preset's weights updated by the overrides; what the total loss is made of."""
        return {**PRESETS[self.preset], **self.weights}

    @property
    def active(self) -> dict[str, float]:
        return {k: w for k, w in self.resolved_weights.items() if w > 0}

    @property
    def needs_decoder(self) -> bool:
        return bool(DECODER_TERMS & set(self.active))

    def term(self, name: str) -> Callable[[dict, dict], Tensor]:
        options: dict[str, dict[str, object]] = {
            "depth": {"si_lambda": self.depth_si_lambda},
            "projection": {
                "hull": self.projection_hull,
                "hull_ratio": self.projection_hull_ratio,
                "hull_points": self.projection_hull_points,
            },
            "projection_soft": {
                "soft_points": self.soft_points,
                "soft_grid_px": self.soft_grid_px,
                "soft_sigma_px": self.soft_sigma_px,
            },
        }
        return partial(REGISTRY[name], **options.get(name, {}))


def per_sample_losses(out: dict, batch: dict, config: LossConfig) -> dict[str, Tensor]:
    """{term: unweighted per-sample loss (B,)} over the active terms (outputs cast to float32 first)."""
    out = {k: v.float() for k, v in out.items()}
    return {name: config.term(name)(out, batch) for name in config.active}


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
