"""Rebuild a sweep's Table 2 report: from its folder (trials.json) or from MLflow alone.

    python sweeps/report.py --sweep runs/sweeps/ablation
    python sweeps/report.py --experiment pico-sweeps [--parent RUN_ID] [--tracking-uri URI] --out report/

Writes ablation.md, ablation.csv and ablation.png (mean ± std over seeds beside the published ablation, paired
comparisons with rt, failed cells marked); with --log, also logs them to the sweep's parent run.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pico_dist.errors import run_reporting_errors  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=__doc__)
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--sweep", help="a sweep folder (runs/sweeps/<name>) with trials.json")
    source.add_argument("--experiment", help="an MLflow experiment holding the sweep's parent run")
    parser.add_argument("--parent", default=None, help="the sweep's parent run id (default: the latest sweep)")
    parser.add_argument("--tracking-uri", default=None, help="default $MLFLOW_TRACKING_URI, else ./mlflow.db")
    parser.add_argument("--out", default=None, help="output folder (default: the sweep folder, or ./report)")
    parser.add_argument("--log", action="store_true", help="log the report to the sweep's parent run")
    parser.add_argument("--debug", action="store_true")
    args = parser.parse_args(argv)
    return run_reporting_errors(lambda: _run(args), debug=args.debug)


def _run(args: argparse.Namespace) -> int:
    from pico_dist.sweep.report import log_report, records_from_mlflow, records_from_trials, write_report
    from pico_dist.train.tracking import resolve_tracking_uri

    uri, parent = resolve_tracking_uri(args.tracking_uri), args.parent
    if args.sweep:
        sweep = Path(args.sweep)
        if not (sweep / "trials.json").is_file():
            raise FileNotFoundError(f"{sweep / 'trials.json'}: not a finished sweep folder")
        records = records_from_trials(json.loads((sweep / "trials.json").read_text()))
        state = json.loads((sweep / "sweep.json").read_text()) if (sweep / "sweep.json").is_file() else {}
        parent = parent or state.get("parent_run_id")
        out = Path(args.out or sweep)
    else:
        records = records_from_mlflow(uri, args.experiment, parent)
        out = Path(args.out or "report")
    files = write_report(records, out)
    if args.log:
        if parent is None:
            raise ValueError("--log needs the sweep's parent run (--parent, or a sweep folder with sweep.json)")
        log_report(uri, parent, files)
    print((out / "ablation.md").read_text())
    print(f"wrote {', '.join(str(f) for f in files)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
