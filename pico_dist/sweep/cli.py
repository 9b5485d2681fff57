"""Command-line options shared by ``sweeps/ablation.py`` and ``sweeps/loss_weights.py``."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

from pico_dist.cli import non_negative_int, positive_int
from pico_dist.errors import run_reporting_errors
from pico_dist.sweep.driver import SweepOptions, SweepResult


def _number(text: str, strict: bool) -> float:
    """``text`` as a number > 0 (``strict``) or >= 0, else argparse's error (which names the option)."""
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (value > 0 if strict else value >= 0):
        raise argparse.ArgumentTypeError(f"expected a number {'>' if strict else '>='} 0, got {text!r}")
    return value


def positive_float(text: str) -> float:
    """argparse type: a number > 0."""
    return _number(text, strict=True)


def non_negative_float(text: str) -> float:
    """argparse type: a number >= 0."""
    return _number(text, strict=False)


def add_common_arguments(parser: argparse.ArgumentParser, default_name: str) -> None:
    """Config and data, where the sweep runs (Ray address, resources per trial), fault tolerance, tracking."""
    parser.add_argument("--config", default=None, help="base config (default configs/paper.yaml; smoke: smoke.yaml)")
    parser.add_argument("overrides", nargs="*", help="dotted overrides of the base config, as for train.py")
    parser.add_argument("--data", default=None, help="SurgRIPE-layout root (sets data.root)")
    parser.add_argument("--name", default=None, help=f"sweep name (default {default_name}; smoke-{default_name})")
    parser.add_argument("--out", default="runs/sweeps", help="where runs/sweeps/<name>/ goes")
    parser.add_argument("--address", default=None, help="Ray cluster: auto, host:port or ray://…; default local")
    parser.add_argument(
        "--num-cpus", type=positive_int, default=None, help="CPUs of a local Ray (default all; smoke 2)"
    )
    parser.add_argument(
        "--gpus-per-trial", type=non_negative_float, default=1.0, help="GPUs per trial (ignored without GPUs)"
    )
    parser.add_argument(
        "--cpus-per-trial", type=positive_float, default=None, help="CPUs per trial (default 4; smoke 1)"
    )
    parser.add_argument(
        "--workers-per-trial",
        type=positive_int,
        default=None,
        help="Ray Train workers per trial (default: the GPUs per trial when more than one, else 1)",
    )
    parser.add_argument("--max-concurrent", type=positive_int, default=None, help="at most this many trials at once")
    parser.add_argument(
        "--max-failures", type=non_negative_int, default=2, help="retries of a trial whose process dies"
    )
    parser.add_argument(
        "--checkpoint-every", type=positive_int, default=1, help="report a checkpoint to Tune every N epochs"
    )
    parser.add_argument("--resume", action="store_true", help="continue the interrupted sweep of this name")
    parser.add_argument("--retry-errored", action="store_true", help="with --resume: run errored trials again")
    parser.add_argument("--tracking-uri", default=None, help="MLflow server (default $MLFLOW_TRACKING_URI)")
    parser.add_argument("--experiment", default="pico-sweeps", help="MLflow experiment")
    parser.add_argument("--storage", default=None, help="Tune storage (a shared folder or s3://… on a cluster)")
    parser.add_argument("--smoke", action="store_true", help="the smoke config on a local 2-CPU Ray, in minutes")
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    parser.set_defaults(name_default=default_name)


def options_from(args: argparse.Namespace, root: Path) -> SweepOptions:
    """`SweepOptions` from the parsed arguments (``root``: the repository, for the default configs)."""
    smoke = args.smoke
    config = args.config or str(root / "configs" / ("smoke.yaml" if smoke else "paper.yaml"))
    name = args.name or (f"smoke-{args.name_default}" if smoke else args.name_default)
    data = args.data  # --smoke without --data: its own set, written under the sweep's folder (`prepare_smoke_data`)
    gpus = 0.0 if smoke else args.gpus_per_trial
    workers = args.workers_per_trial or (int(gpus) if gpus > 1 else 1)
    args.workers_per_trial = workers
    return SweepOptions(
        name=name,
        config=config,
        overrides=list(args.overrides),
        data_root=data,
        out_root=args.out,
        address=args.address,
        num_cpus=args.num_cpus or (2 if smoke and args.address is None else None),
        gpus_per_trial=gpus,
        cpus_per_trial=args.cpus_per_trial or (1.0 if smoke else 4.0),
        max_concurrent=args.max_concurrent,
        max_failures=args.max_failures,
        checkpoint_every=args.checkpoint_every,
        resume=args.resume,
        retry_errored=args.retry_errored,
        tracking_uri=args.tracking_uri,
        experiment=args.experiment,
        storage_path=args.storage,
    )


def prepare_smoke_data(opts: SweepOptions, tool: str = "LND") -> str:
    """The smoke sweep's data root, set on ``opts``: ``--data`` as given, which must already hold a ``tool`` TRAIN
    split (the smoke sweep never writes into it), or, without ``--data``, a tiny synthetic set (16 TRAIN, 4 TEST,
    4 TEST_OCC) that the sweep owns, under ``<sweep folder>/smoke-data`` (written once, then reused)."""
    if opts.data_root is not None:
        train = Path(opts.data_root) / tool / "TRAIN"
        if not train.is_dir():
            raise FileNotFoundError(
                f"{train}: --data holds no {tool} TRAIN split; --smoke reads --data and never writes into it "
                "(leave --data out and it writes its own small set under the sweep's folder)"
            )
        return opts.data_root
    root = opts.sweep_dir / "smoke-data"
    if not (root / tool / "TRAIN" / "pose").is_dir():
        from pico_dist.synth.generator import generate_dataset

        generate_dataset(root, tools=(tool,), counts={"TRAIN": 16, "TEST": 4, "TEST_OCC": 4}, workers=2)
    opts.data_root = str(root)
    return opts.data_root


def run_sweep_command(job: Callable[[], int], debug: bool) -> int:
    """Run a sweep script's ``job`` the way ``train.py`` runs training (`pico_dist.train.cli.error_handlers`): a bad
    config is ``config error: …`` (exit 2), an unreachable tracking server ``error: …`` (exit 3), other bad input
    ``error: …`` (exit 1), each one line (the traceback only with ``--debug``)."""
    from pico_dist.train.cli import error_handlers

    return run_reporting_errors(job, debug, error_handlers())


def outcome(name: str, result: SweepResult, interrupted: bool) -> tuple[str, int]:
    """The sweep's last line and exit code: 0 when every trial finished; 1 when any failed (the line counts them:
    "all 6 trials failed" or "2 of 6 trials failed"; each trial's error is in trials.json), or, with
    ``interrupted``, when trials are left to finish (the line says how to continue)."""
    failed = [r for r in result.rows if r.error]
    n = len(result.rows)
    if failed:
        which = f"all {n} trials failed" if len(failed) == n else f"{len(failed)} of {n} trials failed"
        first = failed[0].error
        return f"sweep {name}: {which} (first: {first}); errors in {result.sweep_dir / 'trials.json'}", 1
    if interrupted:
        return f"sweep {name}: interrupted; continue it with --resume --name {name}", 1
    return f"sweep {name}: all {n} trials finished", 0
