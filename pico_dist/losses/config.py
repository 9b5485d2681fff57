"""The config section ``loss``: a set of weighted terms, their options, and the presets of the paper's Table 2.

No torch here (the terms are `pico_dist.losses.terms`, the weighted total `pico_dist.losses.total`), so that a job
config loads, and a bad one fails, without the training stack.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from pico_dist.choices import FieldValueError, check_choices

#: The loss terms by name (`pico_dist.losses.total.REGISTRY` maps each to its function; tested equal).
#: "projection" is the paper's hull term; "projection_soft" the differentiable one.
TERMS = ("seg", "depth", "projection", "projection_soft", "points", "rotation", "translation_xy", "translation_z")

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
        unknown = sorted(set(self.weights) - set(TERMS))
        if unknown:
            raise FieldValueError("weights", f"unknown loss term(s) {unknown}; known: {sorted(TERMS)}")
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

    def term_options(self, name: str) -> dict[str, object]:
        """The keyword options of term ``name`` (`pico_dist.losses.total.loss_term` binds them); {} for a term
        without any."""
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
        return options.get(name, {})
