"""Search the seven loss weights with Optuna's TPE through Ray Tune, trials stopped early by ASHA (or only by the
in-loop rule: ``train.early_stopping.patience`` epochs without improvement).

    python sweeps/loss_weights.py --data /data/SurgRIPE [--trials 40] [--low 0.1 --high 10] [--objective rot]
    python sweeps/loss_weights.py --smoke            # a handful of trials on a local 2-CPU Ray

Objectives (minimised): rot (val/rot_error_deg, default), rot_sym, trans, rot+trans (degrees + mm), add, loss, or
a weighted sum such as ``val/rot_error_deg+0.5*val/trans_error_mm``. The best trial's weights are written as a
config that ``train.py --config`` takes (runs/sweeps/<name>/best_loss_weights.yaml) and logged to the sweep's
MLflow parent run. Exit codes as for sweeps/ablation.py: 0 every trial ran (ASHA's early stops included); 1 a trial
failed (the last line counts them), or bad input; 2 a bad config or override; 3 the tracking server cannot be
reached.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pico_dist.arguments import non_negative_int, positive_int
from pico_dist.sweep.cli import (
    add_common_arguments,
    options_from,
    outcome,
    positive_float,
    prepare_smoke_data,
    run_sweep_command,
)

#: The repository this script sits in (configs/ beside sweeps/), where the default configs are looked for when the
#: installed package's project has none (the image: the package in the venv, the scripts and configs in /app). The
#: package itself is always the installed one: `ray submit` runs a copy of this file from the head's home.
SCRIPT_REPO = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=__doc__)
    add_common_arguments(parser, default_name="loss-weights")
    parser.add_argument("--trials", type=positive_int, default=None, help="number of trials (default 40; smoke 4)")
    parser.add_argument("--low", type=positive_float, default=0.1, help="lower bound of every weight (log-uniform)")
    parser.add_argument("--high", type=positive_float, default=10.0, help="upper bound of every weight")
    parser.add_argument("--objective", default="rot", help="what to minimise (see above)")
    parser.add_argument("--scheduler", choices=["asha", "none"], default="asha", help="none: the in-loop rule only")
    parser.add_argument(
        "--grace-epochs", type=positive_int, default=None, help="ASHA: epochs before a trial can be stopped"
    )
    parser.add_argument("--seed", type=non_negative_int, default=0, help="the search's seed (TPE)")
    args = parser.parse_args(argv)
    return run_sweep_command(lambda: _run(args), debug=args.debug)


def _run(args: argparse.Namespace) -> int:
    from pico_dist.sweep.driver import run_sweep
    from pico_dist.sweep.preflight import trial_configs
    from pico_dist.sweep.search import best_weights_config, search_config
    from pico_dist.sweep.space import loss_weight_space, parse_objective

    opts = options_from(args, SCRIPT_REPO)
    objective = parse_objective(args.objective)
    space = loss_weight_space(args.low, args.high)
    trial_configs(opts.config, opts.overrides, opts.data_root, space)  # a bad config fails before any data is made
    if args.smoke:
        prepare_smoke_data(opts)
    trials = args.trials if args.trials is not None else (4 if args.smoke else 40)
    tune_kw = search_config(opts, trials, args.scheduler, args.grace_epochs, args.seed)
    opts.tags = {"search": f"TPE {trials} trials, weights in [{args.low}, {args.high}], objective {args.objective}"}

    def write_best(result) -> None:
        path, weights = best_weights_config(result, opts)
        shown = ", ".join(f"{k}={v:.3g}" for k, v in weights.items())
        print(f"best loss weights ({args.objective}): {shown}; train with: train.py --config {path}")

    result = run_sweep(
        opts,
        space,
        tune_config_kw=tune_kw,
        workers_per_trial=args.workers_per_trial,
        spec_extra={"objective": objective},
        on_done=write_best,
    )
    print(f"sweep {opts.name}: {len(result.rows)} trials in {result.wall_s:.0f} s; {result.sweep_dir}\n{result.browse}")
    unfinished = any(r.status == "UNFINISHED" for r in result.rows)  # ASHA's early stops are STOPPED, not this
    line, code = outcome(opts.name, result, interrupted=unfinished)
    print(line)
    return code


if __name__ == "__main__":
    sys.exit(main())
