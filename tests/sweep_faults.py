"""A sweep driver for tests/test_sweeps.py: ``rt`` and ``rt+seg`` one at a time on the smoke config, where rt+seg's
learning rate (1e30) overflows the weights so that its loss turns NaN. Run as a script so the test can kill a trial
while the sweep goes on.

    python tests/sweep_faults.py DATA OUT TRACKING_URI EXPERIMENT
"""

from __future__ import annotations

import sys
from dataclasses import asdict
from pathlib import Path

from ray import tune

from pico_dist.sweep.driver import SweepOptions, run_sweep
from pico_dist.sweep.report import records_from_trials, write_report

ROOT = Path(__file__).resolve().parents[1]


def nan_for_rt_seg(spec) -> float:
    return 1e30 if spec.config["loss.preset"] == "rt+seg" else 1e-3


def main(data: str, out: str, tracking_uri: str, experiment: str) -> int:
    opts = SweepOptions(
        name="faults",
        config=str(ROOT / "configs" / "smoke.yaml"),
        overrides=["train.epochs=4", "eval.at_end=false"],
        data_root=data,
        out_root=out,
        num_cpus=2,
        gpus_per_trial=0.0,
        max_concurrent=1,
        max_failures=1,
        tracking_uri=tracking_uri,
        experiment=experiment,
    )
    space = {
        "loss.preset": tune.grid_search(["rt", "rt+seg"]),
        "data.tool": "LND",
        "train.seed": 0,
        "train.optimizer.lr": tune.sample_from(nan_for_rt_seg),
    }

    def report(result) -> None:
        write_report(records_from_trials([asdict(r) for r in result.rows]), result.sweep_dir)

    run_sweep(opts, space, on_done=report)
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
