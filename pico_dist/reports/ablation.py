"""The paper's Table 2 for a sweep over seeds: mean ± std per preset and split, paired comparisons with ``rt``,
beside the published ablation; and its plot.

A *record* is one trial: ``{"preset", "tool", "seed", "status", "error", "metrics": {split_key: {metric: v}}}``
(split keys ``LND``, ``LND_OCC``, … as in `pico_dist.reports.published.split_key`). Failed trials (``error`` set)
count in ``n_failed`` of their cell and nowhere else.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from pico_dist.losses.config import PAPER_ROWS
from pico_dist.reports.published import published_ablation

#: Metrics of the sweep's table, in column order (the paper reports the first two).
ABLATION_METRICS = ("trans_error_mm", "rot_error_deg", "rot_error_sym_deg", "add_10")
#: The metrics compared over paired seeds with the reference preset (lower is better for both).
PAIRED_METRICS = ("trans_error_mm", "rot_error_deg")
REFERENCE_PRESET = "rt"


def _mean_std(values: Sequence[float]) -> tuple[float, float]:
    a = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=np.float64)
    if a.size == 0:
        return math.nan, math.nan
    return float(a.mean()), float(a.std(ddof=1)) if a.size > 1 else 0.0


def _by_cell(records: Sequence[Mapping]) -> dict[tuple[str, str], list[Mapping]]:
    """(split key, preset) -> the records of that cell (failed ones too, with empty metrics)."""
    cells: dict[tuple[str, str], list[Mapping]] = {}
    keys = sorted({k for r in records for k in r.get("metrics", {})} | {r["tool"] for r in records})
    for r in records:
        own = [k for k in keys if k == r["tool"] or k.startswith(f"{r['tool']}_")]
        for key in own:
            cells.setdefault((key, r["preset"]), []).append(r)
    return cells


def _paired(cell: Sequence[Mapping], reference: Sequence[Mapping], key: str, metric: str) -> dict[str, float]:
    """Over the seeds both cells finished: mean/std of (preset − reference) and how many seeds were lower."""
    ref = {r["seed"]: r["metrics"][key][metric] for r in reference if not r.get("error") and key in r["metrics"]}
    diffs = [
        r["metrics"][key][metric] - ref[r["seed"]]
        for r in cell
        if not r.get("error") and key in r["metrics"] and r["seed"] in ref
    ]
    mean, std = _mean_std(diffs)
    return {"mean": mean, "std": std, "n": len(diffs), "lower": int(sum(d < 0 for d in diffs))}


def seed_table(
    records: Sequence[Mapping], presets: Sequence[str], reference: str = REFERENCE_PRESET
) -> list[dict[str, object]]:
    """One row per (split key, preset), splits sorted, presets in ``presets`` order: seeds finished and failed,
    mean and std of `ABLATION_METRICS`, the paper's trans/rot for the same row, and the paired difference with
    ``reference`` for `PAIRED_METRICS` (``d_<metric>_mean/std``, ``d_<metric>_lower`` = seeds with a lower error)."""
    published = {(p["split"], p["losses"]): p for p in published_ablation()}
    cells = _by_cell(records)
    rows = []
    for key in sorted({k for k, _ in cells}):
        for preset in presets:
            cell = cells.get((key, preset))
            if not cell:
                continue
            done = [r for r in cell if not r.get("error") and key in r.get("metrics", {})]
            failed = [r for r in cell if r.get("error")]
            label = PAPER_ROWS.get(preset, "")
            row: dict[str, object] = {
                "split": key,
                "preset": preset,
                "losses": label,
                "seeds": len(done),
                "failed": len(failed),
                "errors": "; ".join(sorted({str(r["error"]) for r in failed})),
            }
            for m in ABLATION_METRICS:
                row[f"{m}_mean"], row[f"{m}_std"] = _mean_std([r["metrics"][key].get(m, math.nan) for r in done])
            p = published.get((key, label), {})
            row["published_trans_error_mm"] = float(p.get("trans_error_mm", math.nan))
            row["published_rot_error_deg"] = float(p.get("rot_error_deg", math.nan))
            ref = cells.get((key, reference), [])
            for m in PAIRED_METRICS:
                d = _paired(cell, ref, key, m) if preset != reference and ref else None
                row[f"d_{m}_mean"] = d["mean"] if d else math.nan
                row[f"d_{m}_std"] = d["std"] if d else math.nan
                row[f"d_{m}_lower"] = f"{d['lower']}/{d['n']}" if d else ""
            rows.append(row)
    return rows


def _pm(mean: float, std: float, decimals: int = 2) -> str:
    if not math.isfinite(mean):
        return "-"
    return f"{mean:.{decimals}f} ± {std:.{decimals}f}" if math.isfinite(std) else f"{mean:.{decimals}f}"


def seed_table_markdown(rows: Sequence[Mapping], reference: str = REFERENCE_PRESET) -> str:
    """The table as Markdown: ``mean ± std`` cells, published figures, paired differences; a failed cell says so."""
    head = (
        "| split | preset | paper's row | seeds | trans (mm) | rot (°) | rot sym (°) | ADD(10%) | "
        f"published trans / rot | Δtrans vs {reference} | Δrot vs {reference} |"
    )
    lines = [head, "|" + "---|" * 11]
    for r in rows:
        seeds = f"{r['seeds']}" + (f" ({r['failed']} failed: {r['errors']})" if r["failed"] else "")
        pub = (
            f"{r['published_trans_error_mm']:.2f} / {r['published_rot_error_deg']:.2f}"
            if math.isfinite(r["published_rot_error_deg"])
            else "-"
        )
        d = {
            m: (f"{_pm(r[f'd_{m}_mean'], r[f'd_{m}_std'])} (lower in {r[f'd_{m}_lower']})" if r[f"d_{m}_lower"] else "")
            for m in PAIRED_METRICS
        }
        cells = [
            r["split"],
            r["preset"],
            r["losses"] or "(ours)",
            seeds,
            _pm(r["trans_error_mm_mean"], r["trans_error_mm_std"]),
            _pm(r["rot_error_deg_mean"], r["rot_error_deg_std"]),
            _pm(r["rot_error_sym_deg_mean"], r["rot_error_sym_deg_std"]),
            _pm(r["add_10_mean"], r["add_10_std"]),
            pub,
            d["trans_error_mm"] or "-",
            d["rot_error_deg"] or "-",
        ]
        lines.append("| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |")
    return "\n".join(lines)


def ablation_plot(rows: Sequence[Mapping], path: str | Path) -> Path:
    """Per split: bars of the mean translation and rotation error per preset with std error bars, the paper's
    figures as black markers (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    splits = sorted({r["split"] for r in rows})
    fig, axes = plt.subplots(2, len(splits), figsize=(4.2 * len(splits), 6.4), squeeze=False)
    for j, key in enumerate(splits):
        sub = [r for r in rows if r["split"] == key]
        x = np.arange(len(sub))
        for i, (metric, pub, unit) in enumerate(
            (("trans_error_mm", "published_trans_error_mm", "mm"), ("rot_error_deg", "published_rot_error_deg", "°"))
        ):
            ax = axes[i][j]
            mean = [r[f"{metric}_mean"] for r in sub]
            std = [r[f"{metric}_std"] for r in sub]
            ax.bar(x, mean, yerr=std, capsize=3, color="tab:blue" if i == 0 else "tab:orange", label="this sweep")
            ax.scatter(x, [r[pub] for r in sub], color="black", marker="_", s=300, zorder=3, label="published")
            for k, r in enumerate(sub):
                if r["failed"]:
                    ax.annotate(f"{r['failed']} failed", (k, 0), ha="center", va="bottom", color="red", fontsize=7)
            ax.set_xticks(x, [r["preset"] for r in sub], rotation=40, ha="right", fontsize=8)
            ax.set_title(f"{key}: {'translation' if i == 0 else 'rotation'} error ({unit})", fontsize=9)
            if j == 0 and i == 0:
                ax.legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
