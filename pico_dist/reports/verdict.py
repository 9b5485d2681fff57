"""Verdicts on the claims of the PICO paper's ablation (Table 2), from bootstrap intervals of contrasts of presets.

A *contrast* is a weighted sum of presets, ``(("rt+seg", 1.0), ("rt", -1.0))`` for ``rt+seg − rt``; its
`ContrastResult` holds one `Interval` per metric (errors in mm and degrees: lower is better). A claim is a list
of *checks*, (contrast, metric, the sign the claim expects). The rule, the same for every claim and split:

- **reproduced**: every check's interval lies entirely on the expected side of 0;
- **refuted**: some check's interval lies entirely on the other side;
- **not resolved at this budget**: otherwise (an interval holds 0, or a preset the check needs did not run).

The same rule on the paper's own numbers (an interval of width 0) says whether the paper's table shows the claim
on a split. For "seg+depth do not add their gains" and "full improves on seg+depth", the metrics checked on a split
are those on which the paper's table shows it (the text claims only translation for ``full`` on LND occluded), or
both when the paper has no row for the split.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass

from pico_dist.reports.bootstrap import Interval

__all__ = [
    "CLAIMS",
    "NOT_RESOLVED",
    "REFUTED",
    "REPRODUCED",
    "Claim",
    "ContrastResult",
    "Verdict",
    "contrast_label",
    "decide",
    "difference",
    "format_interval",
    "interaction",
    "needed_contrasts",
    "verdicts",
]

REPRODUCED = "reproduced"
REFUTED = "refuted"
NOT_RESOLVED = "not resolved at this budget"

TRANS, ROT, ADD = "trans_error_mm", "rot_error_deg", "add_10"
#: The rows of the paper's Table 2, in its order (``full-soft`` is ours: not a row of the paper).
PAPER_PRESETS = ("rt", "rt+seg", "rt+depth", "rt+seg+depth", "full")
#: How the report names a metric, and its unit and scale (ADD(10%) pass rates in percentage points).
METRIC_NAMES = {TRANS: ("trans", "mm", 1.0, 2), ROT: ("rot", "°", 1.0, 2), ADD: ("ADD(10%)", "pp", 100.0, 1)}

Contrast = tuple[tuple[str, float], ...]
Check = tuple[Contrast, str, int]  # (contrast, metric, expected sign of its interval: -1 or +1)


def difference(a: str, b: str) -> Contrast:
    """``a − b``."""
    return ((a, 1.0), (b, -1.0))


def interaction(both: str, first: str, second: str, reference: str) -> Contrast:
    """Δboth − (Δfirst + Δsecond), each Δ from ``reference``: ``both − first − second + reference``; above 0 when
    the combination falls short of the summed gains (for errors, where lower is better)."""
    return ((both, 1.0), (first, -1.0), (second, -1.0), (reference, 1.0))


def contrast_label(c: Contrast) -> str:
    """``rt+seg − rt``; ``rt+seg+depth − rt+seg − rt+depth + rt``."""
    parts = []
    for i, (preset, w) in enumerate(c):
        coef = "" if abs(w) == 1 else f"{abs(w):g}·"
        parts.append((("− " if w < 0 else "") if i == 0 else ("− " if w < 0 else "+ ")) + coef + preset)
    return " ".join(parts)


def format_interval(iv: Interval | None, metric: str, unit: bool = True) -> str:
    """``+3.21 [+1.90, +4.50] °`` in the metric's unit (ADD(10%) in percentage points); the estimate alone when
    the interval is a point (the paper's numbers) or NaN (one seed, no frames); ``-`` when missing."""
    if iv is None or not math.isfinite(iv.estimate):
        return "-"
    _, name, scale, dp = METRIC_NAMES[metric]
    tail = f" {name}" if unit else ""
    e, lo, hi = (scale * v for v in (iv.estimate, iv.low, iv.high))
    if not (math.isfinite(lo) and math.isfinite(hi)) or iv.low == iv.high == iv.estimate:
        return f"{e:+.{dp}f}{tail}"
    return f"{e:+.{dp}f} [{lo:+.{dp}f}, {hi:+.{dp}f}]{tail}"


@dataclass(frozen=True)
class ContrastResult:
    """A contrast's bootstrap intervals per metric, over ``n_seeds`` seeds of ``n_frames`` test frames each
    (``basis``: what was resampled, e.g. "3 seeds × 100 frames")."""

    contrast: Contrast
    intervals: Mapping[str, Interval]
    n_seeds: int
    n_frames: int
    basis: str


@dataclass(frozen=True)
class Claim:
    """One claim of the paper: ``id``, the claim as the report states it, the rule in symbols, where the paper
    states it, and ``checks(published)`` -> the checks deciding it on one split."""

    id: str
    text: str
    rule: str
    stated: str
    checks: Callable[[Mapping[str, Mapping[str, float]]], list[Check]]


@dataclass(frozen=True)
class Verdict:
    """A claim decided on one split: the outcome, the numbers that decide it (a sentence), and what the paper's
    own Table 2 shows on that split (``paper_shows`` None when the paper has no row for it)."""

    claim: str
    text: str
    split: str
    outcome: str
    numbers: str
    paper: str
    paper_shows: bool | None

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


def decide(signs: Sequence[int], expected: int) -> str:
    """The rule above for the signs of a claim's checks (`Interval.sign`; 0 also for a missing interval)."""
    if signs and all(s == expected for s in signs):
        return REPRODUCED
    if any(s == -expected for s in signs):
        return REFUTED
    return NOT_RESOLVED


def _published_interval(c: Contrast, metric: str, published: Mapping[str, Mapping[str, float]]) -> Interval | None:
    """The paper's value of a contrast (an interval of width 0), None when a row or value is missing."""
    values = [published.get(p, {}).get(metric, math.nan) for p, _ in c]
    if not all(math.isfinite(v) for v in values):
        return None
    v = sum(w * x for (_, w), x in zip(c, values, strict=True))
    return Interval(v, v, v)


def _claimed_metrics(c: Contrast, expected: int, published: Mapping[str, Mapping[str, float]]) -> list[str]:
    """The metrics (rotation, translation) on which the paper's table shows ``c`` on the expected side; both when
    it shows it on neither or has no row."""
    shown = [m for m in (ROT, TRANS) if (iv := _published_interval(c, m, published)) and iv.sign() == expected]
    return shown or [ROT, TRANS]


SEG_DEPTH = interaction("rt+seg+depth", "rt+seg", "rt+depth", "rt")
FULL_VS_SEG_DEPTH = difference("full", "rt+seg+depth")

CLAIMS: tuple[Claim, ...] = (
    Claim(
        "seg_improves_rotation",
        "segmentation improves rotation over rt",
        "Δrot(rt+seg − rt) < 0",
        "text: LND and MBF",
        lambda pub: [(difference("rt+seg", "rt"), ROT, -1)],
    ),
    Claim(
        "depth_lowest_translation",
        "depth gives the lowest translation error",
        "Δtrans(P − rt+depth) > 0 for every other row P of Table 2",
        "text: LND, LND occluded and MBF",
        lambda pub: [(difference(p, "rt+depth"), TRANS, 1) for p in PAPER_PRESETS if p != "rt+depth"],
    ),
    Claim(
        "seg_depth_not_additive",
        "seg+depth together do not add their gains",
        "interaction Δ(rt+seg+depth) − (Δ(rt+seg) + Δ(rt+depth)) > 0, each Δ from rt",
        "text: MBF (both metrics) and MBF occluded (translation)",
        lambda pub: [(SEG_DEPTH, m, 1) for m in _claimed_metrics(SEG_DEPTH, 1, pub)],
    ),
    Claim(
        "full_improves_on_seg_depth",
        "full improves on seg+depth",
        "Δ(full − rt+seg+depth) < 0",
        "text: LND, MBF and MBF occluded (both metrics), LND occluded (translation)",
        lambda pub: [(FULL_VS_SEG_DEPTH, m, -1) for m in _claimed_metrics(FULL_VS_SEG_DEPTH, -1, pub)],
    ),
    Claim(
        "full_best_rotation",
        "full has the best rotation",
        "Δrot(P − full) > 0 for every other row P of Table 2",
        "table (bold): LND, MBF and MBF occluded",
        lambda pub: [(difference(p, "full"), ROT, 1) for p in PAPER_PRESETS if p != "full"],
    ),
)


def needed_contrasts() -> list[Contrast]:
    """Every contrast some claim may check, in a fixed order (the report bootstraps each once per split)."""
    out: list[Contrast] = []
    both = {p: {ROT: math.nan, TRANS: math.nan} for p in PAPER_PRESETS}  # no published row: all metrics
    for claim in CLAIMS:
        out += [c for c, _, _ in claim.checks(both) if c not in out]
    return out


def _check_sentence(check: Check, result: ContrastResult | None) -> str:
    c, metric, _ = check
    name = METRIC_NAMES[metric][0]
    if result is None:
        return f"Δ{name}({contrast_label(c)}): not computed (a preset did not run)"
    return f"Δ{name}({contrast_label(c)}) = {format_interval(result.intervals.get(metric), metric)}"


def _paper_sentence(checks: Sequence[Check], published: Mapping[str, Mapping[str, float]]) -> tuple[str, bool | None]:
    found = [_published_interval(c, m, published) for c, m, _ in checks]
    ivs = [iv for iv in found if iv is not None]
    if len(ivs) < len(found):
        return "no published row for this split", None
    shows = decide([iv.sign() for iv in ivs], checks[0][2]) == REPRODUCED
    values = "; ".join(
        f"Δ{METRIC_NAMES[m][0]}({contrast_label(c)}) = {format_interval(iv, m)}"
        for (c, m, _), iv in zip(checks, ivs, strict=True)
    )
    return f"{'shows it' if shows else 'does not show it'}: {values}", shows


def verdict(
    claim: Claim,
    split: str,
    results: Mapping[Contrast, ContrastResult],
    published: Mapping[str, Mapping[str, float]],
) -> Verdict:
    """``claim`` decided on one split from the bootstrap ``results`` of its contrasts (a missing contrast: not
    resolved); ``published``: preset -> {metric: the paper's value} for the split (empty when it has none)."""
    checks = claim.checks(published)
    found = [results.get(c) for c, _, _ in checks]
    signs = [r.intervals[m].sign() if r and m in r.intervals else 0 for r, (_, m, _) in zip(found, checks, strict=True)]
    outcome = decide(signs, checks[0][2])
    numbers = "; ".join(_check_sentence(ch, r) for ch, r in zip(checks, found, strict=True))
    bases = sorted({r.basis for r in found if r is not None})
    if bases:
        numbers += f" (95% CI over {', '.join(bases)})"
    paper, shows = _paper_sentence(checks, published)
    return Verdict(claim.id, claim.text, split, outcome, numbers, paper, shows)


def verdicts(
    split: str,
    results: Mapping[Contrast, ContrastResult],
    published: Mapping[str, Mapping[str, float]],
    claims: Sequence[Claim] = CLAIMS,
) -> list[Verdict]:
    """Every claim decided on one split (see `verdict`)."""
    return [verdict(c, split, results, published) for c in claims]
