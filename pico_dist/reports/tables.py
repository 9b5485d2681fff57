"""Report tables: our metrics beside the paper's published figures, as ``list[dict]`` rows, Markdown and CSV.

A row is a flat dict; missing numbers are ``nan`` (shown as "-" in Markdown, an empty cell in CSV). Our rows
carry ``source = "this run"``; the paper's carry a ``source``/column name saying they are published figures.
Fractions (add_10, adds_10, proj2d_5px, cmd5) stay in 0..1, as in the paper's tables. A results table names the
crop boxes of each row (column ``boxes``, and `results_heading` above the Markdown table): ``detector``, the crop
detector's most confident box (the paper's test-time protocol, the headline), or ``mask``, the ground-truth mask
box (an upper bound: no detector can place the crop better than the mask it is trained on).
"""

from __future__ import annotations

import csv
import math
import numbers
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TypeGuard

from pico_dist.metrics import PoseMetrics
from pico_dist.reports.published import (
    RESULTS_SOURCE,
    published_ablation,
    published_error_analysis,
    published_results,
    split_key,
)

__all__ = [
    "ABLATION_COLUMNS",
    "ERROR_ANALYSIS_COLUMNS",
    "PAPER_ABLATION_ROWS",
    "RESULTS_COLUMNS",
    "THIS_RUN",
    "BOX_SOURCES",
    "PUBLISHED_BOXES",
    "UPPER_BOUND_LABEL",
    "ablation_table",
    "error_analysis_table",
    "results_heading",
    "results_table",
    "to_markdown",
    "write_csv",
    "write_table",
]

THIS_RUN = "this run"

#: Crop box sources -> how a table names them.
BOX_SOURCES = {
    "detector": "detector boxes (the paper's test-time protocol)",
    "mask": "ground-truth mask boxes (an upper bound)",
}
#: The row of `results_table` beside the headline when the headline crops with the detector.
UPPER_BOUND_LABEL = "upper bound (ground-truth mask boxes)"
#: The ``boxes`` cell of the published rows: the challenge's methods saw the test images only.
PUBLISHED_BOXES = "own detection (image only)"

_METRIC_COLUMNS = (
    "trans_error_mm",
    "rot_error_deg",
    "rot_error_sym_deg",
    "add_10",
    "adds_10",
    "proj2d_5px",
    "cmd5",
    "add_mean_mm",
    "xy_error_mm",
    "z_error_mm",
)
#: Columns of `results_table`, in order.
RESULTS_COLUMNS = ("source", "team", "stages", "n_frames", *_METRIC_COLUMNS, "boxes")

#: Columns of `ablation_table`, in order.
ABLATION_COLUMNS = (
    "split",
    "preset",
    "losses",
    "n_frames",
    "trans_error_mm",
    "rot_error_deg",
    "rot_error_sym_deg",
    "add_10",
    "cmd5",
    "published_trans_error_mm",
    "published_rot_error_deg",
)

#: Columns of `error_analysis_table`, in order.
ERROR_ANALYSIS_COLUMNS = (
    "split",
    "n_frames",
    "z_error_mean_mm",
    "xy_error_mean_mm",
    "spearman_z_vs_add",
    "spearman_xy_vs_add",
    "published_z_error_mean_mm",
    "published_xy_error_mean_mm",
    "published_spearman_z_vs_add",
    "published_spearman_xy_vs_add",
)

#: Our loss presets -> the paper's Table 2 "losses" labels (a default for `ablation_table`'s ``paper_rows``).
PAPER_ABLATION_ROWS = {
    "rt": "translation+rotation",
    "rt+seg": "+seg",
    "rt+depth": "+depth",
    "rt+seg+depth": "+seg+depth",
    "full": "+seg+depth+points+projection",
}

_NAN = math.nan


def _check_metrics(name: str, m: object) -> PoseMetrics:
    if not isinstance(m, PoseMetrics):
        raise TypeError(f"{name} must be a pico_dist.metrics.PoseMetrics, got {type(m).__name__}")
    return m


def _metrics_row(m: PoseMetrics) -> dict[str, float | int]:
    row: dict[str, float | int] = {"n_frames": int(m.n_frames)}
    row.update({c: float(getattr(m, c)) for c in _METRIC_COLUMNS})
    return row


# --------------------------------------------------------------------------------------------------------------
# tables


def _check_boxes(boxes: str) -> str:
    if boxes not in BOX_SOURCES:
        raise ValueError(f"boxes must be one of {list(BOX_SOURCES)}, got {boxes!r}")
    return boxes


def results_table(
    tool: str,
    split: str,
    ours: PoseMetrics,
    baseline: PoseMetrics | None,
    ours_label: str = "pico_dist (this run)",
    baseline_label: str = "baseline: mean training pose",
    boxes: str = "detector",
    upper_bound: PoseMetrics | None = None,
) -> list[dict]:
    """Table 1 for one split: the paper's rows for ``split_key(tool, split)``, then ours (cropped with ``boxes``:
    ``detector`` or ``mask``), the mask-box upper bound when given, and the baseline.

    Columns `RESULTS_COLUMNS`. Published rows have ``source = "published (PICO paper, Table 1)"`` and ``nan``
    where the paper gives no number (it reports trans/rot error and ADD(10%) only, no frame counts); our rows
    have ``source = "this run"`` and our values unrounded. ``boxes`` says where each row's crops come from
    (`PUBLISHED_BOXES` for the paper's, ``none`` for the baseline, which crops nothing). A tool without published
    rows gives ours (+ upper bound, + baseline).
    """
    key = split_key(tool, split)
    _check_metrics("ours", ours)
    _check_boxes(boxes)
    for name, m in (("baseline", baseline), ("upper_bound", upper_bound)):
        if m is not None:
            _check_metrics(name, m)
    rows: list[dict] = []
    for p in published_results():
        if p["split"] != key:
            continue
        row: dict = {"source": RESULTS_SOURCE, "team": p["team"], "stages": p["stages"], "n_frames": _NAN}
        row.update({c: float(p.get(c, _NAN)) for c in _METRIC_COLUMNS})
        rows.append({**row, "boxes": PUBLISHED_BOXES})
    rows.append({"source": THIS_RUN, "team": ours_label, "stages": "single", **_metrics_row(ours), "boxes": boxes})
    if upper_bound is not None:
        ub = {"source": THIS_RUN, "team": UPPER_BOUND_LABEL, "stages": "single", **_metrics_row(upper_bound)}
        rows.append({**ub, "boxes": "mask"})
    if baseline is not None:
        rows.append(
            {"source": THIS_RUN, "team": baseline_label, "stages": "", **_metrics_row(baseline), "boxes": "none"}
        )
    return [{c: r[c] for c in RESULTS_COLUMNS} for r in rows]


def results_heading(key: str, n_frames: int, boxes: str, poses_from: str, upper_bound: bool) -> str:
    """The Markdown heading of one split's results table: the split, its frames, the headline's crop boxes, what
    computed the poses, and the rows beside ours."""
    beside = f"beside it the {UPPER_BOUND_LABEL}; " if upper_bound else ""
    return (
        f"### {key}: crops from {BOX_SOURCES[_check_boxes(boxes)]}\n\n"
        f"{n_frames} frames; poses from the {poses_from}; {beside}published figures from the PICO paper, Table 1."
    )


def ablation_table(
    results: Mapping[str, Mapping[str, PoseMetrics]], paper_rows: Mapping[str, str] = PAPER_ABLATION_ROWS
) -> list[dict]:
    """Table 2 for a sweep: ``results[preset][split_key]`` -> our metrics, beside the paper's numbers.

    ``paper_rows`` maps a preset to the paper's "losses" label (default `PAPER_ABLATION_ROWS`). One row per
    (split, preset), grouped by split in order of first appearance, presets in ``results`` order; columns
    `ABLATION_COLUMNS`. ``published_*`` are the paper's trans/rot errors for the same split and label, ``nan``
    where the preset has no paper row (e.g. "full-soft") or the split key none (e.g. "LND_TRAIN"). A label in
    ``paper_rows`` that is not in the paper's table raises ValueError (a typo would silently blank the column).
    """
    if not results:
        raise ValueError("ablation_table needs at least one preset in results")
    published = {(p["split"], p["losses"]): p for p in published_ablation()}
    labels = {lab for _, lab in published}
    for preset, label in paper_rows.items():
        if label not in labels:
            raise ValueError(
                f"paper_rows[{preset!r}] = {label!r} is not a row of the paper's Table 2; "
                f"expected one of {sorted(labels)}"
            )
    splits: list[str] = []
    for preset, per_split in results.items():
        if not per_split:
            raise ValueError(f"results[{preset!r}] holds no splits")
        for key, m in per_split.items():
            _check_metrics(f"results[{preset!r}][{key!r}]", m)
            if key not in splits:
                splits.append(key)
    rows: list[dict] = []
    for key in splits:
        for preset, per_split in results.items():
            if key not in per_split:
                continue
            m = per_split[key]
            label = paper_rows.get(preset, "")
            p = published.get((key, label), {})
            rows.append(
                {
                    "split": key,
                    "preset": preset,
                    "losses": label,
                    "n_frames": int(m.n_frames),
                    "trans_error_mm": float(m.trans_error_mm),
                    "rot_error_deg": float(m.rot_error_deg),
                    "rot_error_sym_deg": float(m.rot_error_sym_deg),
                    "add_10": float(m.add_10),
                    "cmd5": float(m.cmd5),
                    "published_trans_error_mm": float(p.get("trans_error_mm", _NAN)),
                    "published_rot_error_deg": float(p.get("rot_error_deg", _NAN)),
                }
            )
    return rows


def error_analysis_table(per_split: Mapping[str, PoseMetrics]) -> list[dict]:
    """The error decomposition per split key: our mean z / xy errors and Spearman correlations with ADD beside
    the paper's (``published_*``, ``nan`` for a split key the paper does not have). Columns
    `ERROR_ANALYSIS_COLUMNS`, one row per entry of ``per_split`` in its order."""
    if not per_split:
        raise ValueError("error_analysis_table needs at least one split")
    published = {p["split"]: p for p in published_error_analysis()}
    rows: list[dict] = []
    for key, m in per_split.items():
        _check_metrics(f"per_split[{key!r}]", m)
        p = published.get(key, {})
        rows.append(
            {
                "split": key,
                "n_frames": int(m.n_frames),
                "z_error_mean_mm": float(m.z_error_mm),
                "xy_error_mean_mm": float(m.xy_error_mm),
                "spearman_z_vs_add": float(m.spearman_z_add),
                "spearman_xy_vs_add": float(m.spearman_xy_add),
                "published_z_error_mean_mm": float(p.get("z_error_mean_mm", _NAN)),
                "published_xy_error_mean_mm": float(p.get("xy_error_mean_mm", _NAN)),
                "published_spearman_z_vs_add": float(p.get("spearman_z_vs_add", _NAN)),
                "published_spearman_xy_vs_add": float(p.get("spearman_xy_vs_add", _NAN)),
            }
        )
    return rows


# --------------------------------------------------------------------------------------------------------------
# output


def _columns(rows: Sequence[Mapping]) -> list[str]:
    if isinstance(rows, Mapping) or not rows:
        raise ValueError("a table needs a non-empty sequence of row dicts")
    cols: dict[str, None] = {}
    for r in rows:
        if not isinstance(r, Mapping):
            raise TypeError(f"a table row must be a mapping, got {type(r).__name__}")
        cols.update(dict.fromkeys(r))
    return list(cols)


def _is_number(v: object) -> TypeGuard[numbers.Real]:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def _cell(column: str, v: object, decimals: int) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, numbers.Integral):
        return str(int(v))
    if isinstance(v, numbers.Real):
        x = float(v)
        if math.isnan(x):
            return "-"
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        # the paper prints its Spearman correlations with 3 decimals
        return f"{x:.{decimals + 1 if 'spearman' in column else decimals}f}"
    return str(v).replace("|", "\\|").replace("\n", " ")


def to_markdown(rows: Sequence[Mapping], decimals: int = 2) -> str:
    """A GitHub table: a header row, a separator, one line per row (columns in order of first appearance).

    Floats with ``decimals`` places (fractions too, 0..1 as in the paper; Spearman columns one more), ints as
    ints, NaN/None as "-", numeric columns right-aligned. Ends with a newline.
    """
    cols = _columns(rows)
    numeric = [
        any(_is_number(r.get(c)) for r in rows) and not any(isinstance(r.get(c), str) for r in rows) for c in cols
    ]
    lines = [
        "| " + " | ".join(cols) + " |",
        "|" + "|".join("---:" if num else "---" for num in numeric) + "|",
    ]
    for r in rows:
        lines.append("| " + " | ".join(_cell(c, r.get(c), decimals) for c in cols) + " |")
    return "\n".join(lines) + "\n"


def _csv_value(v: object) -> object:
    if v is None:
        return ""
    if _is_number(v) and not isinstance(v, numbers.Integral):
        x = float(v)
        return "" if math.isnan(x) else repr(x)  # repr: exact round trip through float()
    if isinstance(v, numbers.Integral) and not isinstance(v, bool):
        return int(v)
    return v


def write_csv(rows: Sequence[Mapping], path: str | Path) -> Path:
    """Write the rows as CSV (header = columns in order of first appearance, NaN/None as an empty cell, floats
    unrounded); creates the parent folder. Returns the path."""
    cols = _columns(rows)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=cols, restval="")
        w.writeheader()
        for r in rows:
            w.writerow({c: _csv_value(r.get(c)) for c in cols})
    return path


def write_table(
    rows: Sequence[Mapping], stem: str | Path, decimals: int = 2, heading: str | None = None
) -> tuple[Path, Path]:
    """Write ``<stem>.md`` (``heading``, when given, above `to_markdown`) and ``<stem>.csv`` (`write_csv`); returns
    (md_path, csv_path)."""
    stem = Path(stem)
    md = stem.parent / f"{stem.name}.md"
    text = (f"{heading}\n\n" if heading else "") + to_markdown(rows, decimals=decimals)
    md.parent.mkdir(parents=True, exist_ok=True)
    md.write_text(text, encoding="utf-8")
    return md, write_csv(rows, stem.parent / f"{stem.name}.csv")
