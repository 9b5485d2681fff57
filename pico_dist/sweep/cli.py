"""Command-line options shared by ``sweeps/ablation.py`` and ``sweeps/loss_weights.py``.

The scripts import the installed ``pico_dist`` (``ray submit`` runs a copy of the script from the head's home), so
their defaults come from it too: the base configs are ``configs/`` of the project the package is installed from
(`default_config`). Paths (``--data``, ``--out``, ``--storage``, ``--config``) are paths on the machine the driver runs
on: the head, under ``ray submit``.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from pathlib import Path

from pico_dist.arguments import non_negative_int, positive_int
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
    parser.add_argument(
        "--config",
        default=None,
        help="base config (default: configs/paper.yaml, smoke: configs/smoke.yaml, of the project pico_dist is "
        "installed from)",
    )
    parser.add_argument("overrides", nargs="*", help="dotted overrides of the base config, as for train.py")
    parser.add_argument(
        "--data", default=None, help="SurgRIPE-layout root (sets data.root); a path on the machine the driver runs on"
    )
    parser.add_argument("--name", default=None, help=f"sweep name (default {default_name}; smoke-{default_name})")
    parser.add_argument(
        "--out", default="runs/sweeps", help="where runs/sweeps/<name>/ goes (relative: to the working folder)"
    )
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
    parser.add_argument(
        "--tracking-uri",
        default=None,
        help="MLflow server (default $MLFLOW_TRACKING_URI); a sqlite:/// store is served by the sweep itself, on "
        "127.0.0.1 of the driver's machine",
    )
    parser.add_argument(
        "--serve-tracking",
        action="store_true",
        help="on a cluster (--address or $RAY_ADDRESS) without a tracking URI: serve ./mlflow.db from the driver's "
        "machine (only trials on that machine reach it); without it such a sweep is refused",
    )
    parser.add_argument("--experiment", default="pico-sweeps", help="MLflow experiment")
    parser.add_argument("--storage", default=None, help="Tune storage (a shared folder or s3://… on a cluster)")
    parser.add_argument(
        "--smoke",
        action="store_true",
        help="the smoke config, on a local 2-CPU Ray (or the --address cluster), in minutes",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    parser.set_defaults(name_default=default_name)


def default_config(name: str, fallback: Path | None = None, package_root: Path | None = None) -> Path:
    """``configs/<name>`` of the project the installed ``pico_dist`` comes from (``package_root``, default the
    folder above the package: the checkout of an editable install, e.g. ``~/pico-dist`` on a node that
    ``sweeps/cluster-onprem.yaml`` set up), else of ``fallback`` (the sweep script's repository: ``/app`` in the
    image, whose package is installed into the venv's site-packages). FileNotFoundError, saying to pass
    ``--config``, when neither holds it (a script that ``ray submit`` copied beside a non-editable install)."""
    if package_root is None:
        import pico_dist

        package_root = Path(pico_dist.__file__).resolve().parents[1]
    tried = [package_root / "configs" / name] + ([fallback / "configs" / name] if fallback is not None else [])
    for path in tried:
        if path.is_file():
            return path
    shown = " nor ".join(str(p) for p in dict.fromkeys(tried))
    raise FileNotFoundError(f"{shown}: no default config here; pass --config (a path on this machine)")


def cluster_tracking_check(args: argparse.Namespace) -> None:
    """On a Ray cluster (``--address`` or $RAY_ADDRESS) the sweep logs to the MLflow URI it is given and starts no
    server of its own unless asked: without ``--tracking-uri`` and $MLFLOW_TRACKING_URI it is refused (the default
    ./mlflow.db, served on 127.0.0.1, is out of reach of trials on other nodes) unless ``--serve-tracking`` is
    given. A sqlite:/// URI given explicitly is served as on one machine, with a note saying who can reach it."""
    uri = args.tracking_uri or os.environ.get("MLFLOW_TRACKING_URI") or None
    serve = getattr(args, "serve_tracking", False)
    if serve and uri is not None and uri.startswith(("http://", "https://")):
        raise ValueError(f"--serve-tracking: the tracking URI {uri} is a server already; leave one of them out")
    if not (args.address or os.environ.get("RAY_ADDRESS")):
        return
    if uri is None and not serve:
        raise ValueError(
            "--address: a sweep on a Ray cluster logs to an MLflow server every node reaches: pass --tracking-uri "
            "http://HOST:PORT (or set $MLFLOW_TRACKING_URI), or --serve-tracking to serve ./mlflow.db from this "
            "machine (trials on other nodes cannot reach it)"
        )
    if uri is None or not uri.startswith(("http://", "https://")):
        print(
            f"note: serving the tracking store {uri or './mlflow.db'} from this machine on 127.0.0.1: trials on "
            "other nodes of the cluster cannot log to it (give them --tracking-uri http://HOST:PORT)",
            file=sys.stderr,
            flush=True,
        )


def options_from(args: argparse.Namespace, root: Path | None = None) -> SweepOptions:
    """`SweepOptions` from the parsed arguments (``root``: the sweep script's repository, where the default configs
    are looked for when the installed package's project has none: `default_config`). Checks the tracking URI
    against the Ray address first (`cluster_tracking_check`)."""
    cluster_tracking_check(args)
    smoke = args.smoke
    config = args.config or str(default_config("smoke.yaml" if smoke else "paper.yaml", root))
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
