"""`pico-dist` command line: thin wrappers over the library.

Errors are one line, ``error: <file or argument>: <what is wrong>``, with a non-zero exit code; ``--debug``
(before or after the subcommand) or ``PICO_DEBUG=1`` shows the traceback (`pico_dist.errors`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from pico_dist.constants import TOOLS
from pico_dist.errors import debug_requested, run_reporting_errors


def non_negative_int(text: str) -> int:
    """argparse type: an integer >= 0 (argparse names the option in its error)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {value}")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    value = non_negative_int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {value}")
    return value


def _synth(args: argparse.Namespace) -> int:
    try:
        from pico_dist.synth.generator import generate_dataset
    except ModuleNotFoundError as e:  # trimesh / manifold3d: the synth extra
        missing = e.name
        raise OSError(
            f"pico-dist synth needs the synth extra ({missing} is missing): pip install 'pico_dist[synth]'"
        ) from e

    counts = {"TRAIN": args.train, "TEST": args.test, "TEST_OCC": args.test_occ}
    out = generate_dataset(
        args.out, tools=args.tools, counts=counts, seed=args.seed, workers=args.workers, pose_prior=args.pose_prior
    )
    print(f"wrote {sum(counts.values()) * len(args.tools)} frames ({args.pose_prior} pose prior) to {out}")
    return 0


def _check_data(args: argparse.Namespace) -> int:
    from pico_dist.data.validate import check_dataset, format_report

    reports = check_dataset(args.root, progress=True)
    print(format_report(reports))
    return 1 if any(r.problems for r in reports) else 0


def _data_summary(args: argparse.Namespace) -> int:
    from pico_dist.data.summary import summarise
    from pico_dist.data.validate import require_root

    print(summarise(require_root(args.root)))
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from pico_dist.train.evaluate import evaluate_checkpoint

    device = args.device or ("cuda" if __import__("torch").cuda.is_available() else "cpu")
    out = args.out or str(Path(args.checkpoint).resolve().parent.parent / "eval")
    report = evaluate_checkpoint(args.checkpoint, args.data, args.tool, args.splits, out, device=device)
    print(report.markdown)
    print(f"\nwrote predictions, tables and the error-decomposition plot to {out}")
    if report.mlflow_run_id:  # where the checkpoint's training run is, to compare it with others
        from pico_dist.train.tracking import resolve_tracking_uri, run_browse_lines

        for line in run_browse_lines(resolve_tracking_uri(report.tracking_uri), report.mlflow_run_id, "training run"):
            print(line)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pico-dist", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    debug_help = "show the Python traceback of an error (or PICO_DEBUG=1)"
    parser.add_argument("--debug", action="store_true", help=debug_help)
    # The same flag after the subcommand; SUPPRESS keeps a subparser from resetting the top-level value.
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=debug_help)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("synth", parents=[common], help="write a synthetic data set in the SurgRIPE layout")
    p.add_argument("--out", required=True, help="output root (gets <TOOL>/<SPLIT>/...)")
    p.add_argument("--tools", nargs="+", default=list(TOOLS), choices=list(TOOLS))
    p.add_argument("--train", type=non_negative_int, default=20, help="TRAIN frames per tool")
    p.add_argument("--test", type=non_negative_int, default=8, help="TEST frames per tool")
    p.add_argument("--test-occ", type=non_negative_int, default=8, help="TEST_OCC (occluded) frames per tool")
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.add_argument("--workers", type=positive_int, default=1, help="parallel rendering processes")
    p.add_argument(
        "--pose-prior",
        choices=["surgripe", "wide"],
        default="surgripe",
        help="surgripe: a fixed port as in the challenge (shaft from one side, roll within ±60°); wide: any roll",
    )
    p.set_defaults(func=_synth)

    p = sub.add_parser("check-data", parents=[common], help="validate a SurgRIPE-layout root; exit 1 on any problem")
    p.add_argument("root")
    p.set_defaults(func=_check_data)

    p = sub.add_parser(
        "evaluate", parents=[common], help="official metrics of a checkpoint on test splits, beside the published ones"
    )
    p.add_argument("--checkpoint", required=True, help="a pico_dist checkpoint (runs/<run>/checkpoints/best.pt)")
    p.add_argument("--data", required=True, help="SurgRIPE-layout root")
    p.add_argument("--tool", default="LND")
    p.add_argument("--splits", nargs="+", default=["TEST", "TEST_OCC"])
    p.add_argument("--out", default=None, help="output folder (default: <run>/eval)")
    p.add_argument("--device", default=None, help="cpu | cuda (default: cuda when available)")
    p.set_defaults(func=_evaluate)

    p = sub.add_parser(
        "data-summary", parents=[common], help="frames, depth range, mask sizes and pseudo-depth error per split"
    )
    p.add_argument("root")
    p.set_defaults(func=_data_summary)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one subcommand; bad input is one ``error: …`` line on stderr and exit code 1 (argparse's own: 2)."""
    args = build_parser().parse_args(argv)
    return run_reporting_errors(lambda: args.func(args), debug_requested(args.debug))


if __name__ == "__main__":
    sys.exit(main())
