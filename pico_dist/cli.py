"""`pico-dist` command line: thin wrappers over the library."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from pico_dist.constants import TOOLS


def _synth(args: argparse.Namespace) -> int:
    from pico_dist.synth.generator import generate_dataset

    counts = {"TRAIN": args.train, "TEST": args.test, "TEST_OCC": args.test_occ}
    out = generate_dataset(args.out, tools=args.tools, counts=counts, seed=args.seed, workers=args.workers)
    print(f"wrote {sum(counts.values()) * len(args.tools)} frames to {out}")
    return 0


def _check_data(args: argparse.Namespace) -> int:
    from pico_dist.data.surgripe import DataError
    from pico_dist.data.validate import check_dataset, format_report

    try:
        reports = check_dataset(args.root, progress=True)
    except DataError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(format_report(reports))
    return 1 if any(r.problems for r in reports) else 0


def _data_summary(args: argparse.Namespace) -> int:
    from pico_dist.data.summary import summarise

    print(summarise(args.root))
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from pico_dist.train.evaluate import evaluate_checkpoint

    device = args.device or ("cuda" if __import__("torch").cuda.is_available() else "cpu")
    out = args.out or str(Path(args.checkpoint).resolve().parent.parent / "eval")
    report = evaluate_checkpoint(args.checkpoint, args.data, args.tool, args.splits, out, device=device)
    print(report.markdown)
    print(f"\nwrote predictions, tables and the error-decomposition plot to {out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pico-dist", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("synth", help="write a synthetic data set in the SurgRIPE layout")
    p.add_argument("--out", required=True, help="output root (gets <TOOL>/<SPLIT>/...)")
    p.add_argument("--tools", nargs="+", default=list(TOOLS), choices=list(TOOLS))
    p.add_argument("--train", type=int, default=20, help="TRAIN frames per tool")
    p.add_argument("--test", type=int, default=8, help="TEST frames per tool")
    p.add_argument("--test-occ", type=int, default=8, help="TEST_OCC (occluded) frames per tool")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=1, help="parallel rendering processes")
    p.set_defaults(func=_synth)

    p = sub.add_parser("check-data", help="validate a SurgRIPE-layout root; exit 1 on any problem")
    p.add_argument("root")
    p.set_defaults(func=_check_data)

    p = sub.add_parser("evaluate", help="official metrics of a checkpoint on test splits, beside the published ones")
    p.add_argument("--checkpoint", required=True, help="a pico_dist checkpoint (runs/<run>/checkpoints/best.pt)")
    p.add_argument("--data", required=True, help="SurgRIPE-layout root")
    p.add_argument("--tool", default="LND")
    p.add_argument("--splits", nargs="+", default=["TEST", "TEST_OCC"])
    p.add_argument("--out", default=None, help="output folder (default: <run>/eval)")
    p.add_argument("--device", default=None, help="cpu | cuda (default: cuda when available)")
    p.set_defaults(func=_evaluate)

    p = sub.add_parser("data-summary", help="frames, depth range, mask sizes and pseudo-depth error per split")
    p.add_argument("root")
    p.set_defaults(func=_data_summary)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
