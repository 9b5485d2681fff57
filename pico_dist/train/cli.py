"""``train.py`` / ``accelerate launch train.py [--config configs/paper.yaml] data.root=/data/SurgRIPE``.

Without ``--config`` the paper's settings are used: ``configs/paper.yaml`` of the repository (beside
``train.py``), whatever the working directory. Errors are one line (`pico_dist.errors`); ``--debug`` or
``PICO_DEBUG=1`` shows the traceback.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from pico_dist.errors import ErrorHandler, debug_requested, run_reporting_errors

#: The repository root: the folder holding train.py, configs/ and the pico_dist package.
REPO_ROOT = Path(__file__).resolve().parents[2]


def default_config_path() -> Path:
    """``<repository>/configs/paper.yaml`` (resolved from the package's location, not the working directory)."""
    return REPO_ROOT / "configs" / "paper.yaml"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        description="Train PICO (one process, or many under `accelerate launch`).",
        epilog="Overrides are dotted keys: data.root=/data/SurgRIPE data.tool=MBF loss.preset=rt+seg train.epochs=3",
    )
    parser.add_argument(
        "--config",
        type=Path,
        default=None,
        help=f"YAML config: configs/paper.yaml, demo.yaml, smoke.yaml (default: {default_config_path()})",
    )
    parser.add_argument("--debug", action="store_true", help="show the Python traceback of an error (or PICO_DEBUG=1)")
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="with train.output.resume=none: start a new run in a train.output.dir that holds a previous one, "
        "replacing its checkpoints, config, history and evaluation (by default train.py refuses)",
    )
    parser.add_argument("overrides", nargs="*", help="section.key=value")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Parse the command line, load the config and train; exit codes: 0 done, 1 bad input (an unsupported tracking
    URI included), 2 config error (or a usage error), 3 the tracking server (or database) does not answer, or its
    sqlite folder is not writable."""
    args = build_parser().parse_args(argv)

    from pico_dist.train.config import load_config

    def job() -> int:
        cfg = load_config(args.config or default_config_path(), args.overrides)
        from pico_dist.train.preflight import preflight

        checked = preflight(cfg, args.overwrite)  # a bad data folder, split or tracking store fails before torch loads
        from pico_dist.train.loop import train

        train(cfg, overwrite=args.overwrite, checked=checked)
        return 0

    return run_reporting_errors(job, debug_requested(args.debug), error_handlers())


def error_handlers() -> list[ErrorHandler]:
    """How a command that loads a job config reports its errors (``train.py``, the sweep scripts): a bad config
    ``config error: …`` with exit code 2, a tracking store that cannot be used ``error: …`` with exit code 3 (other
    bad input: ``error: …``, 1, `run_reporting_errors`' default)."""
    from pico_dist.errors import TRACKING_EXIT_CODE, TrackingUnavailable
    from pico_dist.train.config import ConfigError

    return [(ConfigError, "config error", 2), (TrackingUnavailable, "error", TRACKING_EXIT_CODE)]
