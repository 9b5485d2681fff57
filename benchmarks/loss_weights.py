"""The loss-weight search at the ablation's budget, answered: TPE + ASHA on ``full``, then its best weights against
the paper's over 3 seeds, with the report's bootstrap interval of the difference.

Runs on ``make ablation``'s data set, detector and caches (``--out``). Where that folder holds no finished grid, it
writes them itself the way ``benchmarks/ablation.py`` does (the same seeded data set and detector; the detector's IoU
is checked against the committed ``benchmarks/results/ablation/detector.json``), takes the grid's ``full`` from the
committed ``ablation_records.json``, and needs ``--trials``:

1. ``sweeps/loss_weights.py`` with ``configs/ablation.yaml`` (the seven weights log-uniform in [0.1, 10], Optuna's
   TPE, ASHA over epochs, objective: validation rotation error), as many trials as fit ``--minutes`` (measured: the
   seconds per epoch of the grid's ``full`` trials, and the epochs ASHA lets a trial run on average);
2. ``sweeps/ablation.py --presets full`` twice over 3 seeds: with the best weights, and with the paper's (every term
   1.0); both evaluated on TEST and TEST_OCC with the detector's boxes and with mask boxes;
3. the difference searched − paper per split and box source, with the 95% interval of a paired two-stage bootstrap
   over seeds and test frames (`pico_dist.reports.ablation.contrast_result`); also against the grid's ``full``
   (``configs/ablation.yaml``'s weights). Written to ``<out>/loss_weights.{md,json}`` and, with
   ``--commit-results``, ``benchmarks/results/loss_weights/``.

``--reuse DIR`` takes a finished search and paper arm from an earlier run's results folder (its
``best_loss_weights.yaml``, ``search_trials.json``, ``paper_arm_records.json`` and the wall times in
``loss_weights_parts.json``) and runs only the searched arm on a data set written as the earlier one was.

    python benchmarks/loss_weights.py [--out runs/ablation] [--minutes 60] [--trials N] [--resume] [--reuse DIR]
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import subprocess
import sys
import time
from pathlib import Path

from ablation import BIN, CONFIG, ROOT, SWEEP_NAME, fill_caches, make_data, make_detector, timed

from pico_dist.arguments import positive_int
from pico_dist.reports.ablation import CI_METRICS, contrast_result
from pico_dist.reports.verdict import METRIC_NAMES, difference
from pico_dist.sweep.report import records_from_trials

RESULTS = ROOT / "benchmarks" / "results" / "loss_weights"
GRID_RESULTS = ROOT / "benchmarks" / "results" / "ablation"
SEARCH = "loss-weights-LND"
ARMS = {"searched": "lw-searched-LND", "paper": "lw-paper-LND"}  # arm -> its sweep's name
PAPER_WEIGHTS = ["loss.weights.rotation=1.0"]  # configs/ablation.yaml weighs rotation 3; the preset's others are 1.0


def asha_mean_epochs(epochs: int, grace: int, reduction: int = 4) -> float:
    """The epochs ASHA lets a trial run on average when each rung keeps 1/``reduction`` of the trials: rungs at
    grace·rᵏ below ``epochs``; a trial stopped at a rung ran that many epochs, a survivor of the last all of them."""
    rungs, r = [], grace
    while r < epochs:
        rungs.append(r)
        r *= reduction
    mean, alive = 0.0, 1.0
    for rung in rungs:
        mean += alive * (1 - 1 / reduction) * rung
        alive /= reduction
    return mean + alive * epochs


def trials_that_fit(out: Path, minutes: float, slots: int, epochs: int) -> tuple[int, dict]:
    """How many search trials fit ``minutes`` on ``slots`` cores, from the grid's ``full`` trials (their seconds per
    epoch and the wall time a trial adds beyond its epochs)."""
    rows = json.loads((out / "sweeps" / SWEEP_NAME / "trials.json").read_text())
    full = [r["metrics"] for r in rows if r["params"].get("loss.preset") == "full" and not r.get("error")]
    if not full:
        raise SystemExit(f"{out}: no finished `full` trial of the grid to size the search by; run make ablation first")
    per_epoch = sum(m["train_s"] / m["done_epochs"] for m in full) / len(full)
    mean_epochs = asha_mean_epochs(epochs, max(1, epochs // 4))
    trial_s = mean_epochs * per_epoch + 20.0  # ~20 s of a trial's start and end (sweep_overhead.json)
    n = max(1, math.floor(minutes * 60 * slots / trial_s))
    return n, {"seconds_per_epoch": per_epoch, "asha_mean_epochs": mean_epochs, "trial_s": trial_s, "trials": n}


def sweep_cmd(script: str, config: Path, name: str, out: Path, data: Path, resume: bool) -> list[str]:
    cmd = [str(BIN / "python"), str(ROOT / "sweeps" / script), "--config", str(config), "--data", str(data)]
    cmd += ["--name", name, "--out", str(out / "sweeps"), "--num-cpus", "2", "--cpus-per-trial", "1"]
    return cmd + (["--resume"] if resume and (out / "sweeps" / name / "tune").is_dir() else [])


def grid_records(out: Path) -> tuple[list[dict], str]:
    """The grid's records and where they came from: its sweep folder in ``out``, else the committed report's."""
    sweep = out / "sweeps" / SWEEP_NAME
    if (sweep / "trials.json").is_file():
        return records_from_trials(json.loads((sweep / "trials.json").read_text()), sweep), str(sweep)
    committed = GRID_RESULTS / "ablation_records.json"
    return json.loads(committed.read_text()), str(committed.relative_to(ROOT))


def arm_records(out: Path, reused: dict[str, list[dict]]) -> tuple[list[dict], str]:
    """The rerun trials of both arms (an arm in ``reused`` from its saved records) and the grid's ``full``, each
    record's preset renamed to its arm; and where the grid's came from."""
    records = []
    for arm, name in ARMS.items():
        sweep = out / "sweeps" / name
        arm_rows = reused.get(arm) or records_from_trials(json.loads((sweep / "trials.json").read_text()), sweep)
        records += [{**r, "preset": arm} for r in arm_rows if r["preset"] == "full"]
    grid, source = grid_records(out)
    return records + [{**r, "preset": "config"} for r in grid if r["preset"] == "full"], source


def prepare(out: Path, parts: dict[str, float], resume: bool) -> tuple[Path, Path, str]:
    """The data set, detector and caches the sweeps run on: ``make ablation``'s, or written here as it writes them.
    Returns them and a line on where they came from."""
    data, detector = out / "data", out / "detector" / "detector.pt"
    if (out / "sweeps" / SWEEP_NAME / "trials.json").is_file():
        return data, detector, f"make ablation's ({out})"
    defaults = argparse.Namespace(train=600, test=100, test_occ=100, data_seed=0, config=str(CONFIG), overrides=[])
    data = make_data(out, defaults, parts)
    detector = make_detector(out, data, parts, resume)
    fill_caches(out, data, defaults, parts)
    ours = json.loads(detector.with_suffix(".json").read_text())["iou"]
    grid = json.loads((GRID_RESULTS / "detector.json").read_text())["iou"]
    gaps = {k: abs(ours[k]["mean_iou"] - grid[k]["mean_iou"]) for k in grid if k in ours}
    line = (
        "the seeded data set written and the detector retrained here as make ablation does them; the detector's mean "
        f"IoU is within {max(gaps.values()):.3f} of the grid's detector on every split"
    )
    return data, detector, line


def rel(path: Path) -> str:
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def reused_run(reuse: Path) -> tuple[dict[str, float], dict[str, list[dict]]]:
    """An earlier run's search and paper-arm wall times (under ``reused_…`` names), and its paper arm's records."""
    times = json.loads((reuse / "loss_weights_parts.json").read_text())
    parts = {f"reused_{k}": times[k] for k in ("search_s", "rerun_paper_s") if k in times}
    return parts, {"paper": json.loads((reuse / "paper_arm_records.json").read_text())}


def compare(records: list[dict], draws: int = 10_000) -> list[dict]:
    """searched − paper and searched − config per split key and box source: estimate and 95% interval per metric."""
    rows = []
    keys = sorted({k for r in records for k in r.get("metrics", {})})
    boxes = ["detector", "mask"]
    for box in boxes:
        for key in keys:
            for other in ("paper", "config"):
                res = contrast_result(records, difference("searched", other), "LND", key, box, draws)
                if res is None:
                    continue
                for m in CI_METRICS:
                    iv = res.intervals[m]
                    rows.append(
                        {"box": box, "split": key, "vs": other, "metric": m, "basis": res.basis, **iv.as_dict()}
                    )
    return rows


def markdown(rows: list[dict], weights: dict, sizing: dict, parts: dict, sources: dict) -> str:
    lines = [
        "# The loss-weight search at the ablation's budget: searched weights against the paper's",
        "",
        "Best weights (TPE + ASHA on `full`, objective: validation rotation error): "
        + ", ".join(f"{k} {v:.3g}" for k, v in sorted(weights.items())),
        "",
        f"Search: {sizing['trials']} trials (sized to the budget: {sizing['seconds_per_epoch']:.1f} s per epoch, "
        f"{sizing['asha_mean_epochs']:.1f} epochs per trial under ASHA on average)."
        if "seconds_per_epoch" in sizing
        else f"Search: {sizing['trials']} trials, and the paper arm, taken from `{sizing['reused_from']}`"
        " (written there by an earlier run of this script on a data set and detector written the same way)."
        if "reused_from" in sizing
        else f"Search: {sizing['trials']} trials (given).",
        "",
        f"Data set and detector: {sources['data']}. The grid's `full` (the `config` arm): {sources['grid']}.",
        "",
        "Differences searched − paper (every weight 1.0) and searched − config (`configs/ablation.yaml`, the grid's "
        "`full`), mean over seeds, with the 95% interval of a paired two-stage bootstrap over seeds and test frames. "
        "An interval that holds 0 means: no difference beyond seed and frame noise at this budget.",
        "",
        "| boxes | split | vs | metric | difference | 95% interval | basis |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        name, unit, scale, _ = METRIC_NAMES[r["metric"]]
        lines.append(
            f"| {r['box']} | {r['split']} | {r['vs']} | {name} | {r['estimate'] * scale:+.2f} {unit} | "
            f"[{r['low'] * scale:+.2f}, {r['high'] * scale:+.2f}] | {r['basis']} |"
        )
    lines += [
        "",
        "Wall time per part: " + ", ".join(f"{k.removesuffix('_s')} {v / 60:.1f} min" for k, v in parts.items()),
    ]
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=__doc__)
    parser.add_argument("--out", default=str(ROOT / "runs" / "ablation"), help="the folder make ablation wrote")
    parser.add_argument("--minutes", type=float, default=60.0, help="the search's wall-time budget")
    parser.add_argument("--trials", type=positive_int, default=None, help="search trials (default: as many as fit)")
    parser.add_argument("--seeds", type=positive_int, default=3)
    parser.add_argument("--resume", action="store_true")
    parser.add_argument("--commit-results", action="store_true")
    parser.add_argument("--reuse", default=None, help="a results folder whose search and paper arm to take")
    args = parser.parse_args()
    out = Path(args.out).resolve()
    from pico_dist.train.config import load_config

    has_grid = (out / "sweeps" / SWEEP_NAME / "trials.json").is_file()
    reuse = Path(args.reuse).resolve() if args.reuse else None
    if not has_grid and args.trials is None and reuse is None:
        raise SystemExit(f"{out}: no make ablation grid there to size the search by; give --trials N")
    if reuse is not None:
        n, sizing = len(json.loads((reuse / "search_trials.json").read_text())), {"reused_from": rel(reuse)}
    elif has_grid:
        n, sizing = trials_that_fit(out, args.minutes, 2, load_config(CONFIG).train.epochs)
    else:
        n, sizing = args.trials, {}
    sizing["trials"] = n = args.trials if args.trials is not None and reuse is None else n
    out.mkdir(parents=True, exist_ok=True)
    env = {"MLFLOW_TRACKING_URI": f"sqlite:///{out / 'mlflow.db'}", "TQDM_DISABLE": "1"}
    parts_file = out / "loss_weights_parts.json"
    parts = json.loads(parts_file.read_text()) if args.resume and parts_file.is_file() else {}
    reused_times, reused_arms = reused_run(reuse) if reuse is not None else ({}, {})
    try:
        data, detector, data_source = prepare(out, parts, args.resume)
        shared = [f"eval.detector={detector}", "eval.box_source=detector", f"data.cache_dir={out / 'cache'}"]
        # The reruns evaluate at the end: the searched arm's config is the search's best trial's, which has
        # eval.at_end=false (a search trial is scored on validation only), so it must be turned on again here.
        rerun_eval = ["eval.at_end=true", *shared]
        best = out / "sweeps" / SEARCH / "best_loss_weights.yaml"
        if reuse is None:
            search = sweep_cmd("loss_weights.py", CONFIG, SEARCH, out, data, args.resume)
            timed(parts, "search_s", search + ["--trials", str(n), "eval.at_end=false", *shared[2:]], env)
        else:
            best = reuse / "best_loss_weights.yaml"
        reruns = ["--presets", "full", "--tools", "LND", "--seeds", str(args.seeds)]
        searched = sweep_cmd("ablation.py", best, ARMS["searched"], out, data, args.resume)
        timed(parts, "rerun_searched_s", searched + reruns + rerun_eval, env)
        if reuse is None:
            paper = sweep_cmd("ablation.py", CONFIG, ARMS["paper"], out, data, args.resume)
            timed(parts, "rerun_paper_s", paper + reruns + rerun_eval + PAPER_WEIGHTS, env)
    except subprocess.CalledProcessError as e:
        step = Path(e.cmd[1]).name
        print(f"[loss-weights] {step} exited {e.returncode}; continue with --resume (make loss-weights RESUME=1)")
        return 1
    finally:
        parts_file.write_text(json.dumps(parts, indent=1))
    start = time.perf_counter()
    weights = load_config(best).loss.weights
    records, grid_source = arm_records(out, reused_arms)
    parts = {**reused_times, **parts}
    unevaluated = sorted({r["preset"] for r in records if not r.get("metrics")})
    if unevaluated:
        raise SystemExit(f"{out}: the {', '.join(unevaluated)} arm's trials hold no test metrics; nothing to compare")
    rows = compare(records)
    parts["compare_s"] = time.perf_counter() - start
    sources = {"data": data_source, "grid": grid_source}
    if reuse is not None:
        sources["search_and_paper_arm"] = rel(reuse)
    (out / "loss_weights.md").write_text(markdown(rows, dict(weights), sizing, parts, sources))
    result = {"weights": dict(weights), "sizing": sizing, "sources": sources, "parts_s": parts, "differences": rows}
    (out / "loss_weights.json").write_text(json.dumps(result, indent=1))
    print((out / "loss_weights.md").read_text())
    if args.commit_results:
        RESULTS.mkdir(parents=True, exist_ok=True)
        for f in ("loss_weights.md", "loss_weights.json"):
            shutil.copy2(out / f, RESULTS / f)
        shutil.copy2(best, RESULTS / "best_loss_weights.yaml")
    return 0


if __name__ == "__main__":
    sys.exit(main())
