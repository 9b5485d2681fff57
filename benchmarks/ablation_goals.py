"""The ablation's goal figures, measured from a finished ``make ablation`` run, each beside its goal: the seed spread
of ``full``'s TEST rotation, ``full`` against the mean-pose baseline on TEST and TEST_OCC (detector boxes, the
headline; mask boxes beside), and the wall time of the whole run. ``benchmarks/ablation.py`` runs it at its end.

    python benchmarks/ablation_goals.py [--out runs/ablation] [--commit-results]

Writes ``<out>/ablation_goals.{json,md}`` (and, with ``--commit-results``, into ``benchmarks/results/ablation/``).
The wall time is what this run took on this machine; the trials' own times (Tune's ``time_total_s``) are beside it,
so that a run that shared the machine with other work can be told from one that did not.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shutil
import statistics
import sys
from pathlib import Path

from _results import commit, cpu_flags
from ablation import RESULTS, ROOT, SWEEP_NAME

#: The issue's goals: seed spread (std / mean of full's TEST rotation), full / baseline rotation per split, minutes.
GOALS = {"seed_spread": 0.15, "TEST": 0.35, "TEST_OCC": 0.60, "wall_min": 100.0}
SPLIT_KEYS = {"TEST": "LND", "TEST_OCC": "LND_OCC"}


def rotation(rows: list[dict], preset: str, prefix: str, key: str) -> list[float]:
    """``<prefix>/<key>/rot_error_deg`` of each finished trial of ``preset`` (one per seed), in seed order."""
    chosen = sorted(
        (r for r in rows if r["params"].get("loss.preset") == preset), key=lambda r: r["params"]["train.seed"]
    )
    return [
        r["metrics"][f"{prefix}/{key}/rot_error_deg"] for r in chosen if f"{prefix}/{key}/rot_error_deg" in r["metrics"]
    ]


def goal(value: float, limit: float) -> dict:
    return {"value": value, "goal": limit, "met": value <= limit}


def goal_figures(rows: list[dict], parts_s: dict[str, float]) -> dict:
    """Every goal of the ablation from the grid's trials.json rows and the run's part times (seconds)."""
    full = rotation(rows, "full", "test", "LND")
    mean, std = statistics.mean(full), statistics.stdev(full)  # the report's ± (sample std over seeds)
    out: dict = {"full_test_rot_deg": {"per_seed": full, "mean": mean, "std": std}}
    out["seed_spread"] = goal(std / mean, GOALS["seed_spread"])
    for split, key in SPLIT_KEYS.items():
        baseline = statistics.mean(r["metrics"][f"baseline/{key}/rot_error_deg"] for r in rows)
        detector = statistics.mean(rotation(rows, "full", "test", key))
        mask = statistics.mean(rotation(rows, "full", "test_mask", key))
        out[split] = {
            **goal(detector / baseline, GOALS[split]),
            "full_rot_deg": detector,
            "baseline_rot_deg": baseline,
            "mask_boxes": {"full_rot_deg": mask, "ratio": mask / baseline},
        }
    trial_s = [r["metrics"]["time_total_s"] for r in rows]
    out["wall_min"] = {
        **goal(sum(parts_s.values()) / 60, GOALS["wall_min"]),
        "parts_min": {k.removesuffix("_s"): v / 60 for k, v in parts_s.items()},
        "trial_min": {"min": min(trial_s) / 60, "median": statistics.median(trial_s) / 60, "max": max(trial_s) / 60},
        "trials": len(trial_s),
    }
    return out


def markdown(g: dict, facts: dict) -> str:
    def met(d: dict) -> str:
        return "met" if d["met"] else "**not met**"

    f, w = g["full_test_rot_deg"], g["wall_min"]
    lines = [
        "# The ablation's goals, measured",
        "",
        f"{facts['date']}, {facts['machine']}, CPU features {', '.join(facts['cpu_flags']) or 'none'}, "
        f"commit {facts['commit']}.",
        "",
        "| goal | measured | limit | |",
        "|---|---|---|---|",
        f"| seed spread: std / mean of `full`'s TEST rotation over {len(f['per_seed'])} seeds | "
        f"{g['seed_spread']['value']:.3f} ({f['std']:.2f}° / {f['mean']:.2f}°; seeds "
        f"{', '.join(f'{x:.2f}' for x in f['per_seed'])}°) | ≤ {GOALS['seed_spread']} | {met(g['seed_spread'])} |",
    ]
    for split in SPLIT_KEYS:
        s = g[split]
        lines.append(
            f"| {split}: `full` / mean-pose baseline, rotation (detector boxes) | {s['value']:.3f} "
            f"({s['full_rot_deg']:.2f}° / {s['baseline_rot_deg']:.2f}°; mask boxes {s['mask_boxes']['ratio']:.3f}) "
            f"| ≤ {GOALS[split]} | {met(s)} |"
        )
    parts = ", ".join(f"{k} {v:.1f}" for k, v in w["parts_min"].items())
    t = w["trial_min"]
    lines += [
        f"| wall time of the whole run (min) | {w['value']:.1f} ({parts}) | ≤ {GOALS['wall_min']:.0f} | {met(w)} |",
        "",
        f"Each of the {w['trials']} trials took {t['min']:.1f}–{t['max']:.1f} min (median {t['median']:.1f}), "
        "two at a time, evaluation included.",
        "",
    ]
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=__doc__)
    parser.add_argument("--out", default=str(ROOT / "runs" / "ablation"), help="the folder make ablation wrote")
    parser.add_argument("--commit-results", action="store_true")
    args = parser.parse_args()
    out = Path(args.out).resolve()
    rows = [r for r in json.loads((out / "sweeps" / SWEEP_NAME / "trials.json").read_text()) if not r.get("error")]
    parts = json.loads((out / "parts.json").read_text())
    facts = {
        "date": datetime.date.today().isoformat(),
        "machine": f"{platform.machine()}, {len(os.sched_getaffinity(0))} cores",
        "cpu_flags": cpu_flags(),
        "commit": commit(),
    }
    g = {**goal_figures(rows, parts), "facts": facts}
    (out / "ablation_goals.json").write_text(json.dumps(g, indent=1) + "\n")
    (out / "ablation_goals.md").write_text(markdown(g, facts))
    print((out / "ablation_goals.md").read_text())
    if args.commit_results:
        RESULTS.mkdir(parents=True, exist_ok=True)
        for name in ("ablation_goals.json", "ablation_goals.md"):
            shutil.copy2(out / name, RESULTS / name)
    return 0


if __name__ == "__main__":
    sys.exit(main())
