"""The paper's Table 2 over seeds, with a verdict: mean ± std per preset and split beside the published ablation,
each preset's difference from ``rt`` with a 95% bootstrap interval (`pico_dist.reports.bootstrap`), and the
paper's claims decided from such intervals (`pico_dist.reports.verdict`); as Markdown, CSV rows and a plot.

A *record* is one trial::

    {"preset", "tool", "seed", "status", "error",
     "box_source": "detector" | "mask",            # the headline's crop boxes (missing: "mask")
     "metrics": {split_key: {metric: v}},          # the headline (MLflow ``test/<key>/<metric>``)
     "metrics_mask": {split_key: {metric: v}},     # ground-truth mask boxes, the upper bound (``test_mask/``)
     "frames": {box: {split_key: {"name": [...], metric: [...]}}}}   # per-frame errors (``frames_<box>_<key>.csv``)

(split keys ``LND``, ``LND_OCC``, … as in `pico_dist.reports.published.split_key`). Failed trials (``error``
set) count in ``n_failed`` of their cell and nowhere else. Every table names its crop boxes: the headline's
(``detector`` when the trials cropped with the detector, the paper's protocol) and mask boxes beside it.

No torch: this module imports numpy and the other report modules only (matplotlib inside `ablation_plot`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pico_dist.reports.bootstrap import DRAWS, LEVEL, Interval, hierarchical_intervals
from pico_dist.reports.published import published_ablation
from pico_dist.reports.tables import BOX_SOURCES, PAPER_ABLATION_ROWS
from pico_dist.reports.verdict import (
    CLAIMS,
    METRIC_NAMES,
    Contrast,
    ContrastResult,
    contrast_label,
    difference,
    format_interval,
    needed_contrasts,
    verdicts,
)

#: Metrics of the sweep's table, in column order (the paper reports the first two).
ABLATION_METRICS = ("trans_error_mm", "rot_error_deg", "rot_error_sym_deg", "add_10")
#: The metrics with a bootstrap interval of each preset's difference from the reference (per-frame values).
CI_METRICS = ("trans_error_mm", "rot_error_deg", "add_10")
PAIRED_METRICS = CI_METRICS
REFERENCE_PRESET = "rt"
#: Split-key suffix -> the data split it is the key of (TRAIN keys are validation: no CIs, no verdicts).
TEST_SPLITS = {"": "TEST", "_OCC": "TEST_OCC"}


# ------------------------------------------------------------------------------------------------ records


def box_source(record: Mapping) -> str:
    """The crop boxes of a record's headline metrics (records from before the detector protocol: ``mask``)."""
    return record.get("box_source") or "mask"


def metrics_of(record: Mapping, box: str) -> Mapping[str, Mapping[str, float]]:
    """``{split_key: {metric: v}}`` of a record with ``box`` crop boxes (empty when it has none)."""
    if box == box_source(record):
        return record.get("metrics", {})
    return record.get("metrics_mask", {}) if box == "mask" else {}


def headline_box(records: Sequence[Mapping]) -> tuple[str, str | None]:
    """(the report's headline box source, a note when the trials disagree). Trials that cropped with different
    boxes cannot be compared, so a mixed sweep reports mask boxes, which every trial evaluated."""
    done = [r for r in records if not r.get("error")]
    counts: dict[str, int] = {}
    for r in done:
        counts[box_source(r)] = counts.get(box_source(r), 0) + 1
    if len(counts) <= 1:
        return (next(iter(counts)) if counts else "mask"), None
    seen = ", ".join(f"{k}: {v}" for k, v in sorted(counts.items()))
    return "mask", f"the trials' headline boxes differ ({seen} trials): every table uses mask boxes"


def preset_order(presets: Iterable[str]) -> list[str]:
    """The paper's Table 2 rows first, in its order, then the others (``full-soft``, ours) sorted."""
    names = set(presets)
    return [p for p in PAPER_ABLATION_ROWS if p in names] + sorted(names - set(PAPER_ABLATION_ROWS))


def test_split(key: str, tool: str) -> str | None:
    """``TEST`` for key ``LND`` of tool LND, ``TEST_OCC`` for ``LND_OCC``; None for other keys (``LND_TRAIN``)."""
    return next((split for suffix, split in TEST_SPLITS.items() if key == f"{tool}{suffix}"), None)


def _mean_std(values: Sequence[float]) -> tuple[float, float]:
    a = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=np.float64)
    if a.size == 0:
        return math.nan, math.nan
    return float(a.mean()), float(a.std(ddof=1)) if a.size > 1 else 0.0


def _by_cell(records: Sequence[Mapping], box: str) -> dict[tuple[str, str], list[Mapping]]:
    """(split key, preset) -> the records of that cell (failed ones too, with empty metrics)."""
    cells: dict[tuple[str, str], list[Mapping]] = {}
    keys = sorted({k for r in records for k in metrics_of(r, box)} | {r["tool"] for r in records})
    for r in records:
        own = [k for k in keys if k == r["tool"] or k.startswith(f"{r['tool']}_")]
        for key in own:
            cells.setdefault((key, r["preset"]), []).append(r)
    return cells


def published_by_preset(key: str) -> dict[str, dict[str, float]]:
    """The paper's Table 2 for one split key: preset -> {trans_error_mm, rot_error_deg} (empty: no row)."""
    label_to_preset = {v: k for k, v in PAPER_ABLATION_ROWS.items()}
    return {
        label_to_preset[str(p["losses"])]: {m: float(p[m]) for m in ("trans_error_mm", "rot_error_deg")}
        for p in published_ablation()
        if p["split"] == key and p["losses"] in label_to_preset
    }


# ---------------------------------------------------------------------------------------------- seed table


def seed_table(
    records: Sequence[Mapping],
    presets: Sequence[str],
    reference: str = REFERENCE_PRESET,
    box: str | None = None,
    deltas: Mapping[tuple[str, str], ContrastResult] | None = None,
) -> list[dict[str, object]]:
    """One row per (split key, preset) with ``box`` crop boxes (default: the headline's), splits sorted, presets
    in ``presets`` order: seeds finished and failed, mean and std of `ABLATION_METRICS`, the paper's trans/rot,
    and from ``deltas[(key, preset)]`` the difference from ``reference`` with its interval for `CI_METRICS`
    (``d_<metric>``, ``d_<metric>_low/high``, ``d_seeds``, ``d_basis``)."""
    box = box or headline_box(records)[0]
    cells = _by_cell(records, box)
    rows = []
    for key in sorted({k for k, _ in cells}):
        published = published_by_preset(key)
        for preset in presets:
            cell = cells.get((key, preset))
            if cell:
                d = (deltas or {}).get((key, preset)) if preset != reference else None
                rows.append(_seed_row(cell, key, preset, box, published.get(preset, {}), d))
    return rows


def _seed_row(
    cell: Sequence[Mapping], key: str, preset: str, box: str, published: Mapping[str, float], d: ContrastResult | None
) -> dict[str, object]:
    done = [r for r in cell if not r.get("error") and key in metrics_of(r, box)]
    failed = [r for r in cell if r.get("error")]
    row: dict[str, object] = {
        "boxes": box,
        "split": key,
        "test_split": test_split(key, cell[0]["tool"]) or "",
        "preset": preset,
        "losses": PAPER_ABLATION_ROWS.get(preset, ""),
        "seeds": len(done),
        "failed": len(failed),
        "errors": "; ".join(sorted({str(r["error"]) for r in failed})),
    }
    for m in ABLATION_METRICS:
        row[f"{m}_mean"], row[f"{m}_std"] = _mean_std([metrics_of(r, box)[key].get(m, math.nan) for r in done])
    row["published_trans_error_mm"] = float(published.get("trans_error_mm", math.nan))
    row["published_rot_error_deg"] = float(published.get("rot_error_deg", math.nan))
    for m in CI_METRICS:
        iv = d.intervals.get(m) if d else None
        row[f"d_{m}"], row[f"d_{m}_low"], row[f"d_{m}_high"] = (iv.estimate, iv.low, iv.high) if iv else (math.nan,) * 3
    row["d_seeds"] = d.n_seeds if d else 0
    row["d_basis"] = d.basis if d else ""
    return row


# ------------------------------------------------------------------------------------------------ contrasts


def _runs(records: Sequence[Mapping], preset: str, tool: str, key: str, box: str) -> dict[int, Mapping]:
    """seed -> the finished record of (preset, tool) with ``box`` metrics for ``key``."""
    return {
        int(r["seed"]): r
        for r in records
        if r["preset"] == preset and r["tool"] == tool and not r.get("error") and key in metrics_of(r, box)
    }


def _frame_matrix(frames: Mapping[str, Sequence], where: str) -> tuple[tuple[str, ...], np.ndarray]:
    """(frame names sorted, (n, len(CI_METRICS)) values in that order) of one run's per-frame columns."""
    missing = [c for c in ("name", *CI_METRICS) if c not in frames]
    if missing:
        raise ValueError(f"{where}: per-frame errors lack the column(s) {missing}")
    names = [str(n) for n in frames["name"]]
    if len(set(names)) != len(names):
        raise ValueError(f"{where}: frame names repeat")
    order = np.argsort(names, kind="stable")
    x = np.asarray([np.asarray(frames[m], dtype=np.float64) for m in CI_METRICS]).T
    if x.shape[0] != len(names):
        raise ValueError(f"{where}: the per-frame columns do not all have {len(names)} values")
    return tuple(names[i] for i in order), x[order]


def _per_seed(
    records: Sequence[Mapping], contrast: Contrast, tool: str, key: str, box: str
) -> tuple[list[np.ndarray], bool] | None:
    """The per-frame contrast of each seed every preset of ``contrast`` finished, (n_frames, len(CI_METRICS)),
    and whether they are per-frame (False: per-frame errors are missing, one row per seed, its mean metrics).
    None when no seed has them all."""
    runs = {p: _runs(records, p, tool, key, box) for p, _ in contrast}
    seeds = sorted(set.intersection(*(set(r) for r in runs.values())))
    if not seeds:
        return None
    frames = {(p, s): runs[p][s].get("frames", {}).get(box, {}).get(key) for p, _ in contrast for s in seeds}
    if any(f is None for f in frames.values()):
        return [
            np.asarray([[_seed_contrast(runs, contrast, s, key, box, m) for m in CI_METRICS]]) for s in seeds
        ], False
    out = []
    for s in seeds:
        mats = {p: _frame_matrix(frames[(p, s)], f"{p} {tool} seed {s} {key} ({box} boxes)") for p, _ in contrast}
        names = {mats[p][0] for p in mats}
        if len(names) != 1:
            raise ValueError(f"{key} seed {s} ({box} boxes): {', '.join(mats)} were evaluated on different frames")
        terms = [w * mats[p][1] for p, w in contrast]
        out.append(sum(terms[1:], start=terms[0]))
    return out, True


def _seed_contrast(
    runs: Mapping[str, Mapping[int, Mapping]], contrast: Contrast, seed: int, key: str, box: str, metric: str
) -> float:
    found = {p: metrics_of(runs[p][seed], box)[key].get(metric) for p, _ in contrast}
    values = {p: v for p, v in found.items() if v is not None}
    missing = [p for p in found if p not in values]
    if missing:
        raise ValueError(f"{', '.join(missing)} seed {seed}: no {metric} for {key} ({box} boxes)")
    return sum(w * values[p] for p, w in contrast)


def _basis(per_seed: Sequence[np.ndarray], per_frame: bool) -> str:
    n = sorted({a.shape[0] for a in per_seed})
    seeds = f"{len(per_seed)} seed{'s' if len(per_seed) > 1 else ''}"
    if not per_frame:
        return f"{seeds} (seed means only: no per-frame errors)" + ("; no interval" if len(per_seed) < 2 else "")
    frames = f"{n[0]}" if len(n) == 1 else f"{n[0]}–{n[-1]}"
    return f"{seeds} × {frames} frames" + (" (frames only: one seed)" if len(per_seed) == 1 else "")


def contrast_result(
    records: Sequence[Mapping], contrast: Contrast, tool: str, key: str, box: str, draws: int = DRAWS, seed: int = 0
) -> ContrastResult | None:
    """The bootstrap intervals of ``contrast`` on split ``key`` with ``box`` crops (None: a preset never finished).
    Without per-frame errors the seeds alone are resampled (no interval with one seed)."""
    got = _per_seed(records, contrast, tool, key, box)
    if got is None:
        return None
    per_seed, per_frame = got
    if per_frame or len(per_seed) > 1:
        ivs = hierarchical_intervals(per_seed, draws=draws, seed=seed, level=LEVEL)
    else:
        ivs = [Interval(float(v), math.nan, math.nan) for v in per_seed[0][0]]
    n_frames = per_seed[0].shape[0] if per_frame else 0
    return ContrastResult(
        contrast, dict(zip(CI_METRICS, ivs, strict=True)), len(per_seed), n_frames, _basis(per_seed, per_frame)
    )


def split_contrasts(
    records: Sequence[Mapping],
    tool: str,
    key: str,
    box: str,
    presets: Sequence[str],
    reference: str = REFERENCE_PRESET,
    draws: int = DRAWS,
    seed: int = 0,
) -> dict[Contrast, ContrastResult]:
    """Every preset's difference from ``reference`` and every contrast a claim checks, on one split."""
    wanted = [difference(p, reference) for p in presets if p != reference]
    wanted += [c for c in needed_contrasts() if c not in wanted]
    out = {}
    for c in wanted:
        result = contrast_result(records, c, tool, key, box, draws, seed)
        if result is not None:
            out[c] = result
    return out


# ------------------------------------------------------------------------------------------------- report


def ablation_report(
    records: Sequence[Mapping],
    presets: Sequence[str] | None = None,
    reference: str = REFERENCE_PRESET,
    draws: int = DRAWS,
    seed: int = 0,
    timings: Mapping[str, float] | None = None,
) -> dict[str, Any]:
    """Everything behind the report, as plain values (JSON-able): the headline box source, one seed table per
    box source (headline first, then mask boxes), the bootstrap intervals of every contrast, the verdicts per box
    source and split, the failed trials and ``timings`` ({part: seconds})."""
    records = sorted(records, key=lambda r: (r["preset"], r["tool"], int(r["seed"])))
    presets = list(presets) if presets is not None else preset_order(r["preset"] for r in records)
    presets = [p for p in presets if any(r["preset"] == p for r in records)]
    headline, note = headline_box(records)
    boxes = [headline] + (["mask"] if headline != "mask" else [])
    # every tool's TEST split has a row, so that a sweep whose trials all failed (or were not evaluated) still
    # reports its cells and their errors
    evaluated = {(r["tool"], k) for r in records for k in metrics_of(r, headline) if test_split(k, r["tool"])}
    splits = sorted(evaluated | {(r["tool"], r["tool"]) for r in records})
    tables, contrasts, decided = {}, {}, {}
    for box in boxes:
        per_split = {k: split_contrasts(records, tool, k, box, presets, reference, draws, seed) for tool, k in splits}
        deltas = {
            (k, p): cs[difference(p, reference)]
            for k, cs in per_split.items()
            for p in presets
            if difference(p, reference) in cs
        }
        tables[box] = seed_table(records, presets, reference, box, deltas)
        contrasts[box] = {k: [_contrast_dict(r) for r in cs.values()] for k, cs in per_split.items()}
        decided[box] = [v.as_dict() for k, cs in per_split.items() for v in verdicts(k, cs, published_by_preset(k))]
    if not any(tables.values()):
        raise ValueError("no trial of the sweep has results to report")
    return {
        "headline": headline,
        "note": note,
        "boxes": boxes,
        "reference": reference,
        "presets": presets,
        "splits": [k for _, k in splits],
        "bootstrap": {"draws": draws, "seed": seed, "level": LEVEL, "metrics": list(CI_METRICS)},
        "claims": [{"id": c.id, "text": c.text, "rule": c.rule, "stated": c.stated} for c in CLAIMS],
        "tables": tables,
        "contrasts": contrasts,
        "verdicts": decided,
        "failed": [{k: r[k] for k in ("preset", "tool", "seed", "error")} for r in records if r.get("error")],
        "timings": dict(timings or {}),
    }


def _contrast_dict(r: ContrastResult) -> dict[str, object]:
    return {
        "label": contrast_label(r.contrast),
        "contrast": [[p, w] for p, w in r.contrast],
        "n_seeds": r.n_seeds,
        "n_frames": r.n_frames,
        "basis": r.basis,
        "intervals": {m: iv.as_dict() for m, iv in r.intervals.items()},
    }


# ----------------------------------------------------------------------------------------------- markdown


def _md_row(cells: Iterable[object]) -> str:
    return "| " + " | ".join(str(c).replace("|", "\\|").replace("\n", " ") for c in cells) + " |"


def _md_table(head: Sequence[str], rows: Iterable[Sequence[object]]) -> list[str]:
    return [_md_row(head), "|" + "---|" * len(head), *(_md_row(r) for r in rows)]


def _pm(row: Mapping, metric: str) -> str:
    """``mean ± std`` of a seed-table row (ADD(10%) in %); ``-`` when the cell has no finished seed."""
    mean, std = row[f"{metric}_mean"], row[f"{metric}_std"]
    if mean is None or not math.isfinite(mean):
        return "-"
    scale, dp = (100.0, 1) if metric == "add_10" else (1.0, 2)
    return f"{scale * mean:.{dp}f} ± {scale * std:.{dp}f}"


def _delta(row: Mapping, metric: str) -> str:
    iv = Interval(row[f"d_{metric}"], row[f"d_{metric}_low"], row[f"d_{metric}_high"])
    return format_interval(iv, metric, unit=False) if row["d_basis"] else "-"


def _box_label(box: str) -> str:
    return BOX_SOURCES.get(box, f"{box} boxes")


def _split_title(row: Mapping) -> str:
    return f"{row['split']} ({row['test_split']})" if row["test_split"] else str(row["split"])


def _split_name(key: str, report: Mapping) -> str:
    """``LND (TEST)`` for a split key of the report."""
    row = next((r for r in report["tables"][report["headline"]] if r["split"] == key), None)
    return _split_title(row) if row else key


def _intro(report: Mapping) -> list[str]:
    head, b = report["headline"], report["bootstrap"]
    if head == "mask":
        crops = f"Crops: **{_box_label('mask')}**: no detector boxes, so the headline is the upper bound, not the "
        crops += "paper's protocol."
    else:
        crops = f"Crops: **{_box_label(head)}** (the headline); beside them {_box_label('mask')}."
    return [
        "# Ablation over seeds (the PICO paper's Table 2), with a verdict on its claims",
        "",
        crops + (f" Note: {report['note']}." if report["note"] else ""),
        "",
        f"Mean ± std over seeds; rotation is the paper's rot_error_deg (rot sym: the symmetry-aware error); ADD(10%) "
        f"in %. Published: the PICO paper's Table 2 (rows {', '.join(PAPER_ABLATION_ROWS)}; other presets are ours). "
        f"Intervals: {100 * b['level']:.0f}% percentile bootstrap of the mean over seeds, resampling the seeds and, "
        f"within each drawn seed, its test frames, with the same frames for every preset compared (paired); "
        f"{b['draws']} draws, seed {b['seed']}.",
    ]


def _means_section(report: Mapping) -> list[str]:
    head, mask = report["headline"], report["headline"] != "mask"
    by = {(r["split"], r["preset"]): r for r in report["tables"].get("mask", [])} if mask else {}
    lines = ["", "## Mean ± std over seeds"]
    columns = ["preset", "paper's row", "seeds", "trans (mm)", "rot (°)", "rot sym (°)", "ADD(10%) (%)"]
    columns += ["mask boxes: trans / rot / ADD(10%)"] if mask else []
    columns += ["published trans / rot"]
    for key in report["splits"]:
        rows = [r for r in report["tables"][head] if r["split"] == key]
        if not rows:
            continue
        lines += ["", f"### {_split_title(rows[0])}: {_box_label(head)}" + (", mask boxes beside" if mask else ""), ""]
        body = []
        for r in rows:
            seeds = f"{r['seeds']}" + (f" ({r['failed']} failed: {r['errors']})" if r["failed"] else "")
            cells = [r["preset"], r["losses"] or "(ours)", seeds] + [_pm(r, m) for m in ABLATION_METRICS]
            if mask:
                m = by.get((key, r["preset"]))
                cells.append(" / ".join(_pm(m, x) for x in CI_METRICS) if m else "-")
            pub = r["published_rot_error_deg"]
            cells.append(
                f"{r['published_trans_error_mm']:.2f} / {pub:.2f}" if pub is not None and math.isfinite(pub) else "-"
            )
            body.append(cells)
        lines += _md_table(columns, body)
    return lines


def _published_delta(report: Mapping, key: str, preset: str) -> str:
    pub = published_by_preset(key)
    ref = report["reference"]
    if preset not in pub or ref not in pub:
        return "-"
    d = {m: pub[preset][m] - pub[ref][m] for m in ("trans_error_mm", "rot_error_deg")}
    return f"{d['trans_error_mm']:+.2f} / {d['rot_error_deg']:+.2f}"


def _delta_section(report: Mapping) -> list[str]:
    head, ref, mask = report["headline"], report["reference"], report["headline"] != "mask"
    by = {(r["split"], r["preset"]): r for r in report["tables"].get("mask", [])} if mask else {}
    names = {m: METRIC_NAMES[m] for m in CI_METRICS}
    columns = ["preset"] + [f"Δ{n[0]} vs {ref} ({n[1]})" for n in names.values()]
    columns += [f"mask boxes: {' / '.join(f'Δ{n[0]}' for n in names.values())}"] if mask else []
    columns += [f"published Δtrans / Δrot vs {ref}", "over"]
    lines = ["", f"## Difference from {ref}, {100 * report['bootstrap']['level']:.0f}% CI"]
    for key in report["splits"]:
        rows = [r for r in report["tables"][head] if r["split"] == key and r["preset"] != ref]
        if not rows:
            continue
        lines += ["", f"### {_split_title(rows[0])}: {_box_label(head)}" + (", mask boxes beside" if mask else ""), ""]
        body = []
        for r in rows:
            cells = [r["preset"]] + [_delta(r, m) for m in CI_METRICS]
            if mask:
                m = by.get((key, r["preset"]))
                cells.append(" / ".join(_delta(m, x) for x in CI_METRICS) if m else "-")
            cells += [_published_delta(report, key, r["preset"]), r["d_basis"] or "no paired seed"]
            body.append(cells)
        lines += _md_table(columns, body)
    return lines


def _verdict_section(report: Mapping) -> list[str]:
    lines = [
        "",
        "## Verdicts on the paper's claims",
        "",
        "Per split, from the intervals above: **reproduced** when every deciding interval lies on the claimed side "
        "of 0, **refuted** when one lies entirely on the other side, else **not resolved at this budget**. The same "
        "rule on the paper's own numbers says whether its Table 2 shows the claim on that split.",
        "",
    ]
    claims = [(c["text"], c["rule"], c["stated"]) for c in report["claims"]]
    lines += _md_table(["claim", "rule", "where the paper states it"], claims)
    untested = sorted({str(p["split"]) for p in published_ablation()} - set(report["splits"]))
    tested = ", ".join(_split_name(k, report) for k in report["splits"])
    lines += ["", f"Splits of this sweep: {tested}" + (f"; not in it: {', '.join(untested)}." if untested else ".")]
    for box in report["boxes"]:
        lines += ["", f"### {_box_label(box)}" + (" (the headline)" if box == report["headline"] else ""), ""]
        rows = [
            (v["text"], _split_name(v["split"], report), f"**{v['outcome']}**", v["numbers"], v["paper"])
            for v in report["verdicts"][box]
        ]
        lines += _md_table(["claim", "split", "outcome", "deciding numbers", "the paper's Table 2 on this split"], rows)
    return lines


def _tail_sections(report: Mapping) -> list[str]:
    lines = []
    if report["failed"]:
        lines += ["", "## Failed trials", ""]
        lines += [f"- {r['preset']} {r['tool']} seed {r['seed']}: {r['error']}" for r in report["failed"]]
    if report["timings"]:
        total = sum(report["timings"].values())
        rows = [(k.removesuffix("_s"), f"{v:.0f}", f"{v / 60:.1f}") for k, v in report["timings"].items()]
        lines += ["", "## Wall time per part", ""]
        lines += _md_table(["part", "s", "min"], [*rows, ("total", f"{total:.0f}", f"{total / 60:.1f}")])
    return lines


def report_markdown(report: Mapping) -> str:
    """The report as Markdown: means ± std beside the paper, differences from the reference with intervals,
    verdicts, failed trials and the wall time per part; every table names its crop boxes."""
    parts = [_intro(report), _means_section(report), _delta_section(report), _verdict_section(report)]
    return "\n".join(line for part in parts + [_tail_sections(report)] for line in part) + "\n"


# ---------------------------------------------------------------------------------------------------- plot


def ablation_plot(report: Mapping, path: str | Path) -> Path:
    """Per split (columns): translation, rotation and ADD(10%) (rows) per preset, mean over seeds with std error
    bars, headline boxes and mask boxes side by side, the paper's figures as black markers (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    splits = report["splits"]
    fig, axes = plt.subplots(3, len(splits), figsize=(4.6 * len(splits), 9.0), squeeze=False)
    for j, key in enumerate(splits):
        for i, metric in enumerate(CI_METRICS):
            _plot_panel(axes[i][j], report, key, metric)
            if i == 0 and j == 0:
                axes[i][j].legend(fontsize=7)
    fig.suptitle(f"Ablation over seeds (mean ± std), headline: {_box_label(report['headline'])}", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _plot_panel(ax, report: Mapping, key: str, metric: str) -> None:
    """One split's bars of one metric: a bar per preset and box source, failed seeds noted in red."""
    boxes = report["boxes"]
    head = [r for r in report["tables"][boxes[0]] if r["split"] == key]
    presets, x, width = [r["preset"] for r in head], np.arange(len(head)), 0.8 / len(boxes)
    name, unit, scale, _ = METRIC_NAMES[metric]
    for b, box in enumerate(boxes):
        rows = {r["preset"]: r for r in report["tables"][box] if r["split"] == key}
        mean = [_num(rows.get(p, {}).get(f"{metric}_mean")) * scale for p in presets]
        std = [_num(rows.get(p, {}).get(f"{metric}_std")) * scale for p in presets]
        shift = (b - (len(boxes) - 1) / 2) * width
        ax.bar(x + shift, mean, width, yerr=std, capsize=2, color=("tab:blue", "tab:gray")[b], label=f"{box} boxes")
    if metric in ("trans_error_mm", "rot_error_deg"):
        pub = published_by_preset(key)
        values = [pub.get(p, {}).get(metric, math.nan) for p in presets]
        ax.scatter(x, values, color="black", marker="_", s=300, zorder=3, label="published (Table 2)")
    for k, r in enumerate(head):
        if r["failed"]:
            ax.annotate(f"{r['failed']} failed", (k, 0), ha="center", va="bottom", color="red", fontsize=7)
    ax.set_xticks(x, presets, rotation=40, ha="right", fontsize=8)
    ax.set_title(f"{_split_name(key, report)}: {name} ({'%' if metric == 'add_10' else unit})", fontsize=9)


def _num(v: object) -> float:
    return float(v) if isinstance(v, int | float) else math.nan
