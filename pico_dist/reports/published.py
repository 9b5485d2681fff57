"""The paper's published numbers (PICO paper Table 1, Table 2 and the error analysis), shipped as package data.

The CSVs under ``pico_dist/reports/published/`` are copies of ``shared/paper/published_*.csv``. Every loader
returns a fresh ``list[dict]`` (safe to mutate): text columns (``split``, ``team``, ``stages``, ``losses``) as
``str``, every other column as ``float`` (``nan`` for an empty cell). Rows are keyed by a *split key*
(``LND``, ``LND_OCC``, ``MBF``, ``MBF_OCC``), see `split_key`.
"""

from __future__ import annotations

import csv
import io
import math
from functools import cache
from importlib.resources import files

__all__ = [
    "ABLATION_SOURCE",
    "ERROR_ANALYSIS_SOURCE",
    "RESULTS_SOURCE",
    "SPLITS",
    "published_ablation",
    "published_error_analysis",
    "published_results",
    "split_key",
]

RESULTS_SOURCE = "published (PICO paper, Table 1)"
ABLATION_SOURCE = "published (PICO paper, Table 2)"
ERROR_ANALYSIS_SOURCE = "published (PICO paper, error analysis)"

#: split folder name -> suffix of the split key (TRAIN is for validation reporting: it has no published rows).
SPLITS = {"TEST": "", "TEST_OCC": "_OCC", "TRAIN": "_TRAIN"}

_TEXT_COLUMNS = frozenset({"split", "team", "stages", "losses"})


def split_key(tool: str, split: str) -> str:
    """The key of the paper's rows for a data split: (LND, TEST) -> "LND", (LND, TEST_OCC) -> "LND_OCC".

    Same for MBF and for any other tool (which simply has no published rows). TRAIN (validation reporting) maps
    to ``f"{tool}_TRAIN"``, deliberately *not* to the test key, so that validation numbers are never printed
    beside the paper's test-set figures. Tool and split are case-insensitive; the key is upper case.
    """
    if not isinstance(tool, str) or not tool.strip():
        raise ValueError(f"tool must be a non-empty string such as 'LND' or 'MBF', got {tool!r}")
    if not isinstance(split, str) or split.strip().upper() not in SPLITS:
        raise ValueError(f"unknown split {split!r}: expected one of {', '.join(SPLITS)}")
    return tool.strip().upper() + SPLITS[split.strip().upper()]


def _number(column: str, value: str, name: str) -> float:
    if value is None or value.strip() == "":
        return math.nan
    try:
        return float(value)
    except ValueError as err:
        raise ValueError(f"{name}: column {column!r} holds {value!r}, which is not a number") from err


@cache
def _load(name: str) -> tuple[dict[str, str | float], ...]:
    text = (files("pico_dist.reports") / "published" / name).read_text(encoding="utf-8")
    rows = []
    for raw in csv.DictReader(io.StringIO(text)):
        rows.append({k: (v if k in _TEXT_COLUMNS else _number(k, v, name)) for k, v in raw.items()})
    return tuple(rows)


def _fresh(name: str) -> list[dict[str, str | float]]:
    return [dict(row) for row in _load(name)]


def published_results() -> list[dict[str, str | float]]:
    """Table 1: ``split, team, stages, trans_error_mm, rot_error_deg, add_10`` (add_10 a fraction 0..1)."""
    return _fresh("published_results.csv")


def published_ablation() -> list[dict[str, str | float]]:
    """Table 2: ``split, losses, trans_error_mm, rot_error_deg`` (``losses`` e.g. "+seg+depth")."""
    return _fresh("published_ablation.csv")


def published_error_analysis() -> list[dict[str, str | float]]:
    """Error analysis: ``split, z_error_mean_mm, xy_error_mean_mm, spearman_z_vs_add, spearman_xy_vs_add``."""
    return _fresh("published_error_analysis.csv")
