"""The paper's ablation (Table 2) as a Ray Tune grid: presets × tools × seeds, each trial `train.py`'s training.

    python sweeps/ablation.py --data /data/SurgRIPE [--config configs/paper.yaml] [section.key=value ...]
    python sweeps/ablation.py --address auto --data /data/SurgRIPE --tracking-uri URI   # on a running Ray cluster
    ray submit sweeps/cluster-onprem.yaml sweeps/ablation.py -- --address auto --data /data/SurgRIPE --tracking-uri URI
                                      # on the cluster `ray up` started (sweeps/cluster.yaml: the AWS one)
    python sweeps/ablation.py --smoke                    # 6 presets × LND × 1 seed, CPU, minutes
    python sweeps/ablation.py --resume --name NAME --data ...              # continue an interrupted sweep

URI: an MLflow server (http://HOST:PORT) every node reaches. The package is the installed one (`ray submit` runs a
copy of this file from the head's home); --data, --out and --config are paths on the machine the driver runs on (the
head, under `ray submit`).

Writes runs/sweeps/<name>/ (trials, Tune state, trials.json, ablation.md/.csv/.png) and one MLflow parent run
with a child run per trial. Every trial's config and data are checked before Ray or MLflow start. Exit codes: 0
every trial finished; 1 a trial failed or the sweep was interrupted (the last line says which and how many), or bad
input; 2 a bad config or override; 3 the tracking server cannot be reached. Run with --help for every option.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pico_dist.arguments import positive_int
from pico_dist.sweep.cli import (
    add_common_arguments,
    options_from,
    outcome,
    prepare_smoke_data,
    run_sweep_command,
)

#: The repository this script sits in (configs/ beside sweeps/), where the default configs are looked for when the
#: installed package's project has none (the image: the package in the venv, the scripts and configs in /app). The
#: package itself is always the installed one: `ray submit` runs a copy of this file from the head's home.
SCRIPT_REPO = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=__doc__)
    add_common_arguments(parser, default_name="ablation")
    parser.add_argument("--presets", nargs="+", default=None, help="default: the six of Table 2 and full-soft")
    parser.add_argument("--tools", nargs="+", default=None, help="default: LND MBF (smoke: LND)")
    parser.add_argument("--seeds", type=positive_int, default=None, help="seeds 0..N-1 (default 3; smoke: 1)")
    parser.add_argument(
        "--timings", default=None, help="a JSON file of {part: seconds} run before the grid, shown in the report"
    )
    args = parser.parse_args(argv)
    for flag in ("presets", "tools"):
        if any("=" in v for v in getattr(args, flag) or []):
            parser.error(f"--{flag} took a dotted override; put section.key=value overrides before --{flag}")
    return run_sweep_command(lambda: _run(args), debug=args.debug)


def _run(args: argparse.Namespace) -> int:
    from pico_dist.sweep.driver import run_sweep
    from pico_dist.sweep.preflight import trial_configs
    from pico_dist.sweep.report import log_report, records_from_trials, write_report
    from pico_dist.sweep.space import ABLATION_PRESETS, ablation_space

    opts = options_from(args, SCRIPT_REPO)
    presets = args.presets or list(ABLATION_PRESETS)
    tools = args.tools or (["LND"] if args.smoke else ["LND", "MBF"])
    seeds = list(range(args.seeds if args.seeds is not None else (1 if args.smoke else 3)))
    space = ablation_space(presets, tools, seeds)
    trial_configs(opts.config, opts.overrides, opts.data_root, space)  # a bad config fails before any data is made
    if args.smoke:
        prepare_smoke_data(opts)
    opts.tags = {"grid": f"presets={','.join(presets)} tools={','.join(tools)} seeds={len(seeds)}"}

    earlier = json.loads(Path(args.timings).read_text()) if args.timings else {}

    def report(result) -> None:
        from dataclasses import asdict

        records = records_from_trials([asdict(r) for r in result.rows], result.sweep_dir)
        timings = {**earlier, "grid_s": earlier.get("grid_s", 0.0) + result.wall_s}
        files = write_report(records, result.sweep_dir, timings=timings)
        log_report(result.tracking_uri, result.parent_run_id, files)
        print((result.sweep_dir / "ablation.md").read_text())

    result = run_sweep(
        opts,
        space,
        workers_per_trial=args.workers_per_trial,
        on_done=report,
    )
    unfinished = [r for r in result.rows if not r.error and r.status != "TERMINATED"]
    print(
        f"sweep {opts.name}: {len(result.rows)} trials in {result.wall_s:.0f} s; report "
        f"{result.sweep_dir / 'ablation.md'}; MLflow parent run {result.parent_run_id}\n{result.browse}"
    )
    line, code = outcome(opts.name, result, interrupted=bool(unfinished))
    print(line)
    return code


if __name__ == "__main__":
    sys.exit(main())
