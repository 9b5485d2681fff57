"""Rebuild a sweep's Table 2 report: from its folder (trials.json) or from MLflow alone.

    python sweeps/report.py --sweep runs/sweeps/ablation
    python sweeps/report.py --experiment pico-sweeps [--parent RUN_ID] [--tracking-uri URI] --out report/

Writes ablation.md, ablation.csv, ablation_verdicts.json, ablation.png, ablation_report.json and
ablation_records.json: mean ± std over seeds beside the published ablation, each preset's difference from rt with a
95% bootstrap interval (seeds, then test frames within seed), a verdict on each of the paper's claims, failed cells
marked, detector boxes as the headline with mask boxes beside; with --log, also logs them to the sweep's parent run.
The wall time per part comes from --timings (a JSON file of {part: seconds}), else from the report written before
(the sweep folder's ablation_report.json, or the one logged to the parent run).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pico_dist.errors import run_reporting_errors  # the installed package, wherever this file is run from


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=__doc__)
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--sweep", help="a sweep folder (runs/sweeps/<name>) with trials.json")
    source.add_argument("--experiment", help="an MLflow experiment holding the sweep's parent run")
    parser.add_argument("--parent", default=None, help="the sweep's parent run id (default: the latest sweep)")
    parser.add_argument("--tracking-uri", default=None, help="default $MLFLOW_TRACKING_URI, else ./mlflow.db")
    parser.add_argument("--out", default=None, help="output folder (default: the sweep folder, or ./report)")
    parser.add_argument("--log", action="store_true", help="log the report to the sweep's parent run")
    parser.add_argument("--timings", default=None, help="a JSON file of {part: seconds} for the wall-time section")
    parser.add_argument("--debug", action="store_true")
    args = parser.parse_args(argv)
    return run_reporting_errors(lambda: _run(args), debug=args.debug)


def _run(args: argparse.Namespace) -> int:
    from pico_dist.sweep.report import (
        log_report,
        records_from_mlflow,
        records_from_trials,
        sweep_parent_run,
        timings_from_mlflow,
        write_report,
    )
    from pico_dist.tracking.uri import resolve_tracking_uri

    uri, parent = resolve_tracking_uri(args.tracking_uri), args.parent
    if args.sweep:
        sweep = Path(args.sweep)
        if not (sweep / "trials.json").is_file():
            raise FileNotFoundError(f"{sweep / 'trials.json'}: not a finished sweep folder")
        records = records_from_trials(json.loads((sweep / "trials.json").read_text()), sweep)
        state = json.loads((sweep / "sweep.json").read_text()) if (sweep / "sweep.json").is_file() else {}
        parent = parent or state.get("parent_run_id")
        out = Path(args.out or sweep)
        before = sweep / "ablation_report.json"
        timings = json.loads(before.read_text()).get("timings", {}) if before.is_file() else {}
    else:
        _, parent = sweep_parent_run(uri, args.experiment, parent)
        records = records_from_mlflow(uri, args.experiment, parent)
        out = Path(args.out or "report")
        timings = timings_from_mlflow(uri, parent)
    if args.timings:
        timings = json.loads(Path(args.timings).read_text())
    files = write_report(records, out, timings=timings)
    if args.log:
        if parent is None:
            raise ValueError("--log needs the sweep's parent run (--parent, or a sweep folder with sweep.json)")
        log_report(uri, parent, files)
    print((out / "ablation.md").read_text())
    print(f"wrote {', '.join(str(f) for f in files)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
