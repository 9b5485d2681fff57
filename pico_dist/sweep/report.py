"""The sweep's report: Table 2 over seeds (`pico_dist.reports.ablation`) from the trials of a sweep — read from
its ``trials.json`` or from MLflow alone (the parent run's children) — written as Markdown, CSV and a plot, and
logged to the sweep's parent run."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pico_dist.reports.ablation import ablation_plot, seed_table, seed_table_markdown
from pico_dist.reports.tables import write_csv
from pico_dist.sweep.space import ABLATION_PRESETS

TEST_PREFIX = "test/"


def _split_metrics(metrics: Mapping[str, Any]) -> dict[str, dict[str, float]]:
    """``{"test/LND/rot_error_deg": 3.0}`` -> ``{"LND": {"rot_error_deg": 3.0}}``."""
    out: dict[str, dict[str, float]] = {}
    for k, v in metrics.items():
        if k.startswith(TEST_PREFIX) and isinstance(v, int | float):
            key, _, metric = k.removeprefix(TEST_PREFIX).partition("/")
            out.setdefault(key, {})[metric] = float(v)
    return out


def record(preset: str, tool: str, seed: int, metrics: Mapping[str, Any], error: str | None, status: str) -> dict:
    return {
        "preset": preset,
        "tool": tool,
        "seed": int(seed),
        "status": status,
        "error": error,
        "metrics": _split_metrics(metrics),
    }


def records_from_trials(rows: Sequence[Mapping[str, Any]]) -> list[dict]:
    """Records of the ablation trials in ``trials.json`` rows (params with loss.preset, data.tool, train.seed)."""
    out = []
    for r in rows:
        p = r["params"]
        if not {"loss.preset", "data.tool", "train.seed"} <= set(p):
            continue
        out.append(record(p["loss.preset"], p["data.tool"], p["train.seed"], r["metrics"], r["error"], r["status"]))
    return out


def records_from_mlflow(tracking_uri: str, experiment: str, parent_run_id: str | None = None) -> list[dict]:
    """Records rebuilt from MLflow alone: the child runs of ``parent_run_id`` (default: the experiment's latest sweep
    parent), each with its preset/tool/seed params, test metrics, and status (FAILED runs carry their ``error``
    tag)."""
    from mlflow import MlflowClient

    client = MlflowClient(tracking_uri)
    exp = client.get_experiment_by_name(experiment)
    if exp is None:
        raise ValueError(f"MLflow experiment {experiment!r} does not exist at {tracking_uri}")
    if parent_run_id is None:
        parents = client.search_runs([exp.experiment_id], "tags.sweep = 'true'", order_by=["start_time DESC"])
        if not parents:
            raise ValueError(f"experiment {experiment!r} holds no sweep (no run tagged sweep=true)")
        parent_run_id = parents[0].info.run_id
    children = client.search_runs([exp.experiment_id], f"tags.mlflow.parentRunId = '{parent_run_id}'", max_results=5000)
    out = []
    for run in children:
        p = run.data.params
        if not {"loss.preset", "data.tool", "train.seed"} <= set(p):
            continue
        failed = run.info.status == "FAILED"
        error = run.data.tags.get("error", "failed") if failed else None
        out.append(
            record(p["loss.preset"], p["data.tool"], int(p["train.seed"]), run.data.metrics, error, run.info.status)
        )
    return out


def write_report(
    records: Sequence[Mapping], out_dir: str | Path, presets: Sequence[str] = ABLATION_PRESETS
) -> list[Path]:
    """``ablation.md`` (the table, then one line per failed trial), ``ablation.csv`` and ``ablation.png`` under
    out_dir; returns the files."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    present = [p for p in presets if any(r["preset"] == p for r in records)]
    rows = seed_table(records, present)
    if not rows:
        raise ValueError("no trial of the sweep has results to report")
    failed = [r for r in records if r.get("error")]
    md = [
        "# Ablation sweep (Table 2 layout): mean ± std over seeds; published figures from the PICO paper, Table 2",
        "",
        seed_table_markdown(rows),
    ]
    if failed:
        md += ["", "Failed trials:", *[f"- {r['preset']} {r['tool']} seed {r['seed']}: {r['error']}" for r in failed]]
    (out_dir / "ablation.md").write_text("\n".join(md) + "\n")
    write_csv(rows, out_dir / "ablation.csv")
    files = [out_dir / "ablation.md", out_dir / "ablation.csv", ablation_plot(rows, out_dir / "ablation.png")]
    (out_dir / "ablation_records.json").write_text(json.dumps(list(records), indent=1, default=_nan_none))
    return files + [out_dir / "ablation_records.json"]


def _nan_none(v: Any) -> Any:
    return None if isinstance(v, float) and math.isnan(v) else str(v)


def log_report(tracking_uri: str, parent_run_id: str, files: Sequence[Path]) -> None:
    """Log the report files to the sweep's parent run (artifact folder ``report``)."""
    from mlflow import MlflowClient

    client = MlflowClient(tracking_uri)
    for f in files:
        client.log_artifact(parent_run_id, str(f), artifact_path="report")
