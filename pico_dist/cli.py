"""`pico-dist` command line: thin wrappers over the library.

Errors are one line, ``error: <file or argument>: <what is wrong>``, with a non-zero exit code (1 bad input, a
malformed or unsupported tracking URI included; 2 a usage error; 3 an MLflow tracking store that cannot be used:
unreachable in 5 s, or absent); ``--debug`` (before or after the subcommand) or ``PICO_DEBUG=1`` shows the
traceback (`pico_dist.errors`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from pico_dist.arguments import non_negative_int, positive_int
from pico_dist.constants import TOOLS
from pico_dist.errors import (
    TRACKING_EXIT_CODE,
    TrackingUnavailable,
    TrackingUriError,
    debug_requested,
    run_reporting_errors,
)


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
        args.out,
        tools=args.tools,
        counts=counts,
        seed=args.seed,
        workers=args.workers,
        pose_prior=args.pose_prior,
        occlusion=args.occlusion,
        overwrite=args.overwrite,
    )
    n = sum(counts.values()) * len(args.tools)
    print(f"wrote {n} frames ({args.pose_prior} pose prior, {args.occlusion} occlusion) to {out}")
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
    if args.checkpoint:  # what needs no torch first: the checkpoint file and the splits (TRAIN too) are there
        from pico_dist.data.surgripe import require_splits
        from pico_dist.train.checkpoint import checkpoint_file

        checkpoint_file(args.checkpoint)
        require_splits(args.data, args.tool, args.splits)
    from pico_dist.train.evaluate import evaluate_checkpoint, evaluate_export

    if args.model:  # the exported folder on ONNX Runtime: what `pico-dist infer` and the organisers' harness run
        if args.detector or args.device:
            raise ValueError("--model: the exported folder's own detector and onnxruntime's providers are used; "
                             "--detector and --device go with --checkpoint")  # fmt: skip
        out = args.out or str(Path(args.model) / "eval")
        report = evaluate_export(
            args.model, args.data, args.tool, args.splits, out, args.precision, args.box_source or "detector",
            args.batch_size,
        )  # fmt: skip
    else:
        from pico_dist.train.evaluate import check_device

        if args.precision != "auto":
            raise ValueError("--precision goes with --model (an exported folder); a checkpoint runs in PyTorch")
        device = args.device or ("cuda" if __import__("torch").cuda.is_available() else "cpu")
        check_device(device, "--device")
        out = args.out or str(Path(args.checkpoint).resolve().parent.parent / "eval")
        report = evaluate_checkpoint(  # --detector alone: its boxes are the headline; else the stored config's
            args.checkpoint, args.data, args.tool, args.splits, out, device=device, box_source=args.box_source,
            detector=args.detector,
        )  # fmt: skip
    print(report.markdown)
    print(f"\nwrote predictions, tables, per-frame errors and the error-decomposition plot to {out}")
    if report.mlflow_run_id:  # where the checkpoint's training run is, to compare it with others
        _print_run_links(report.tracking_uri, report.mlflow_run_id)
    return 0


def _print_run_links(configured_uri: str | None, run_id: str) -> None:
    """The links to a checkpoint's training run; a tracking store that cannot be used (5 s at most) is one warning
    line, not an error: the evaluation is done."""
    from pico_dist.tracking.ui import run_browse_lines
    from pico_dist.tracking.uri import check_tracking_uri, resolve_tracking_uri, tracking_uri_source

    uri = resolve_tracking_uri(configured_uri)
    try:
        check_tracking_uri(uri, source=tracking_uri_source(configured_uri, "the checkpoint's tracking.tracking_uri"))
    except (TrackingUnavailable, TrackingUriError) as e:
        print(f"warning: no link to the training run {run_id}: {e}", file=sys.stderr)
        return
    for line in run_browse_lines(uri, run_id, "training run"):
        print(line)


def _train_detector(args: argparse.Namespace) -> int:
    from pico_dist.data.surgripe import SurgRIPESplit

    for name in ["TRAIN", *(args.splits or [])]:  # before torch: the splits it reads are there
        SurgRIPESplit(args.data, args.tool, name)
    import torch

    from pico_dist.detect.detector import DetectorConfig
    from pico_dist.detect.train import train_detector

    if args.threads:  # on a machine shared with other work, fewer threads contend less for its cores
        torch.set_num_threads(args.threads)
    config = DetectorConfig(
        input_width=args.input_width, input_height=args.input_height, width=args.width, epochs=args.epochs,
        batch_size=args.batch_size, lr=args.lr, seed=args.seed,
    )  # fmt: skip
    splits = tuple(args.splits) if args.splits is not None else None  # None: TEST and TEST_OCC, those present
    report = train_detector(args.data, args.tool, args.out, config, splits)
    print(report.table())
    print(f"wrote {report.path} ({report.train_s:.0f} s of training on {report.train_frames} TRAIN frames)")
    return 0


def _export(args: argparse.Namespace) -> int:
    from pico_dist.tracking.uri import check_tracking_uri, resolve_tracking_uri, tracking_uri_source

    # A tracking URI it cannot use (exit 1) or a store that does not answer within 5 s, not minutes of MLflow's
    # retries, or is not there (exit 3) is refused first; with --checkpoint, a folder it may not write, before torch
    # loads (`pico_dist.export.folder.refuse_out`, which the export checks again for a run's folder).
    if not args.checkpoint:
        uri = resolve_tracking_uri(args.tracking_uri)
        check_tracking_uri(uri, source=tracking_uri_source(args.tracking_uri, "--tracking-uri"), must_exist=True)
    else:
        from pico_dist.export.folder import refuse_out
        from pico_dist.train.checkpoint import checkpoint_file

        out = args.out or Path(args.checkpoint).resolve().parent.parent / "export"
        refuse_out(out, args.overwrite, {"checkpoint": args.checkpoint, "detector": args.detector})
        checkpoint_file(args.checkpoint)

    from pico_dist.export.pipeline import ExportOptions, export_checkpoint, export_run
    from pico_dist.export.runs import best_run, named_run

    opts = ExportOptions(
        args.data, args.detector, args.int8, args.parity_frames, args.calibration_frames, args.int8_split,
        args.model_name, args.alias,
    )  # fmt: skip
    if args.checkpoint:
        report = export_checkpoint(args.checkpoint, out, opts, args.overwrite)
    else:
        chosen = named_run(uri, args.run_id) if args.run_id else best_run(uri, args.experiment, args.metric, args.mode)
        report = export_run(uri, chosen, args.out, opts, args.overwrite)
    print("\n".join(report.summary_lines()))
    if report.int8 is not None and report.int8.exceeded:
        print(f"warning: INT8 accuracy change beyond the bound: {'; '.join(report.int8.exceeded)}", file=sys.stderr)
    return 0


def _infer(args: argparse.Namespace) -> int:
    from pico_dist.infer.run import InferOptions, infer_images, infer_video
    from pico_dist.infer.runtime import PoseRuntime

    runtime = PoseRuntime(args.model, args.precision, args.threads)
    if args.camera:
        runtime.use_camera(args.camera)  # its K, and frames of another size than K's calibration are refused
    opts = InferOptions(args.batch_size, args.max_frames, not args.no_draw)
    run = infer_images if args.images else infer_video
    report = run(runtime, args.images or args.video, args.out, opts)
    where = report.video or (f"{args.out}/vis" if opts.draw else None)
    drawings = f", drawings in {where}" if where else ""
    print(
        f"{report.frames} frames with {Path(report.model_file).name} ({runtime.pose_session.get_providers()[0]}): "
        f"{report.pipeline_fps:.1f} FPS (image in, pose out: reading, detector, crop, pose network), "
        f"{report.overall_fps:.1f} FPS with writing; poses in {args.out}/pose{drawings}"
    )
    if report.skipped:
        print(f"skipped {len(report.skipped)} unreadable: {', '.join(n for n, _ in report.skipped)}")
    if report.undetected:
        print(f"no detection (cropped whole) in {len(report.undetected)}: {', '.join(report.undetected[:20])}")
    return 0


def _tracking_replay(args: argparse.Namespace) -> int:
    """Send a run's tracking outbox (what its MLflow server did not get before the run ended) into MLflow."""
    from pico_dist.tracking.outbox import outbox_folder, replay
    from pico_dist.tracking.uri import check_tracking_uri

    folder = outbox_folder(args.dir)
    source = "--tracking-uri" if args.tracking_uri else f"recorded in {folder}"
    report = replay(folder, args.tracking_uri, check=lambda uri: check_tracking_uri(uri, source=source))
    if not report.files:
        print(f"nothing to replay in {folder}")
        return 0
    refused = f", {report.refused} refused by the server (warned above)" if report.refused else ""
    earlier = f" ({report.already_sent} sent by an earlier replay)" if report.already_sent else ""
    runs = ", ".join(f"{run_id} at {uri}" for run_id, uri in report.runs.items())
    print(f"sent {report.sent} records from {len(report.files)} outbox files{earlier}{refused} to run {runs}")
    return 0


def _add_tracking_parsers(sub, common: argparse.ArgumentParser) -> None:
    """``tracking replay``: the MLflow logging a run could not send (docs/tracking.md, "When the tracking server is
    down")."""
    p = sub.add_parser("tracking", parents=[common], help="MLflow tracking: replay what a run could not send")
    tracking = p.add_subparsers(dest="tracking_command", required=True)
    p = tracking.add_parser(
        "replay",
        parents=[common],
        help="send a run's tracking outbox (written when its MLflow server was down at the end) into MLflow; "
        "replaying again sends nothing twice",
    )
    p.add_argument("dir", help="the run folder (train.output.dir) or its tracking-outbox/")
    p.add_argument(
        "--tracking-uri", default=None, help="send there instead of the tracking URI each record names (moved server)"
    )
    p.set_defaults(func=_tracking_replay)


def _add_realtime_parsers(sub, common: argparse.ArgumentParser) -> None:
    """train-detector, export and infer: the real-time path (docs/realtime.md)."""
    p = sub.add_parser("train-detector", parents=[common], help="train the crop detector on the TRAIN masks' boxes")
    p.add_argument("--data", required=True, help="SurgRIPE-layout root")
    p.add_argument("--tool", default="LND")
    p.add_argument("--out", required=True, help="folder for detector.pt and detector.json")
    p.add_argument("--epochs", type=positive_int, default=30)
    p.add_argument("--batch-size", type=positive_int, default=8)
    p.add_argument("--lr", type=float, default=3e-3)
    p.add_argument("--width", type=positive_int, default=8, help="channels of the first layer")
    p.add_argument("--input-width", type=positive_int, default=256, help="frames resized to this (multiple of 16)")
    p.add_argument("--input-height", type=positive_int, default=144)
    p.add_argument(
        "--splits", nargs="*", default=None, help="splits to report the IoU on, each must exist (default: TEST and "
        "TEST_OCC, those present)"
    )  # fmt: skip
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.add_argument("--threads", type=positive_int, default=None, help="torch threads (default: torch's, one a core)")
    p.set_defaults(func=_train_detector)

    p = sub.add_parser("export", parents=[common], help="a run's best checkpoint -> ONNX (+INT8), checked, registered")
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--run-id", help="the MLflow run to export")
    which.add_argument("--experiment", help="export the best run of this MLflow experiment (sweep trials included)")
    which.add_argument("--checkpoint", help="export a checkpoint file, without MLflow")
    p.add_argument("--metric", default="val/loss", help="with --experiment: the metric that ranks the runs")
    p.add_argument("--mode", choices=["min", "max"], default="min", help="with --experiment: lower or higher is better")
    p.add_argument("--tracking-uri", default=None, help="MLflow (default $MLFLOW_TRACKING_URI, else ./mlflow.db)")
    p.add_argument("--out", default=None, help="output folder (default <run>/export); written whole or not at all")
    p.add_argument(
        "--overwrite", action="store_true", help="replace --out when it is not empty (by default export refuses)"
    )
    p.add_argument("--data", default=None, help="data for parity, calibration and INT8 checks (default: the run's)")
    p.add_argument("--detector", default=None, help="a detector.pt (pico-dist train-detector) to export beside")
    p.add_argument("--int8", action="store_true", help="add a static-quantised INT8 graph, calibrated on TRAIN crops")
    p.add_argument("--int8-split", default="TEST", help="where the INT8 accuracy change is measured")
    p.add_argument("--parity-frames", type=positive_int, default=16, help="TEST frames of the parity check")
    p.add_argument("--calibration-frames", type=positive_int, default=64, help="TRAIN frames for INT8 calibration")
    p.add_argument("--model-name", default=None, help="registered model name (default pico-<tool>)")
    p.add_argument("--alias", default="champion", help="alias set on the registered version")
    p.set_defaults(func=_export)

    p = sub.add_parser("infer", parents=[common], help="detector -> crop -> pose on images or a video (ONNX Runtime)")
    p.add_argument("--model", required=True, help="a folder written by pico-dist export")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--images", help="a folder of images")
    src.add_argument("--video", help="a video file")
    p.add_argument("--out", required=True, help="output folder: pose/<i>.npy, vis/ or <video>_pose.mp4, summary.json")
    p.add_argument("--precision", choices=["auto", "fp32", "int8"], default="auto", help="auto: INT8 when exported")
    p.add_argument("--batch-size", type=positive_int, default=8)
    p.add_argument("--threads", type=positive_int, default=None, help="onnxruntime threads (default: one per core)")
    p.add_argument("--max-frames", type=positive_int, default=None, help="only the first N frames")
    p.add_argument("--camera", default=None, help="a SurgRIPE config.yaml whose K replaces the model's camera")
    p.add_argument("--no-draw", action="store_true", help="poses only, no drawings")
    p.set_defaults(func=_infer)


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
    p.add_argument(
        "--occlusion",
        choices=["surgripe", "harsh"],
        default="surgripe",
        help="TEST_OCC occluders. surgripe: 5-25%% of the joint hidden by a small tissue flap or blood drop, as the "
        "paper's occluded split keeps its detector's IoU; harsh: 22-58%% hidden, larger blobs and other instruments' "
        "shafts (TRAIN and TEST do not change)",
    )
    p.add_argument(
        "--overwrite", action="store_true", help="replace --out when it is not empty (by default synth refuses)"
    )
    p.set_defaults(func=_synth)

    p = sub.add_parser("check-data", parents=[common], help="validate a SurgRIPE-layout root; exit 1 on any problem")
    p.add_argument("root")
    p.set_defaults(func=_check_data)

    p = sub.add_parser(
        "evaluate",
        parents=[common],
        help="official metrics of a checkpoint or an exported folder on test splits, beside the published ones",
    )
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--checkpoint", help="a pico_dist checkpoint (runs/<run>/checkpoints/best.pt), in PyTorch")
    which.add_argument(
        "--model", help="a folder written by pico-dist export, on ONNX Runtime: the organisers' harness's numbers"
    )
    p.add_argument("--data", required=True, help="SurgRIPE-layout root")
    p.add_argument("--tool", default="LND")
    p.add_argument("--splits", nargs="+", default=["TEST", "TEST_OCC"])
    p.add_argument("--out", default=None, help="output folder (default: <run>/eval, or <model>/eval)")
    p.add_argument(
        "--device", default=None, help="with --checkpoint: cpu | cuda | cuda:<index> (default: cuda when available)"
    )
    p.add_argument("--detector", default=None, help="with --checkpoint: crop with this detector.pt's boxes")
    p.add_argument(
        "--box-source",
        choices=["detector", "mask"],
        default=None,
        help="the headline's crop boxes (default: detector with --model or --detector, else the checkpoint's "
        "eval.box_source); mask boxes are always evaluated beside it, as an upper bound",
    )
    p.add_argument(
        "--precision", choices=["auto", "fp32", "int8"], default="auto", help="with --model: auto = INT8 when exported"
    )
    p.add_argument("--batch-size", type=positive_int, default=16, help="with --model: frames per onnxruntime run")
    p.set_defaults(func=_evaluate)

    p = sub.add_parser(
        "data-summary", parents=[common], help="frames, depth range, mask sizes and pseudo-depth error per split"
    )
    p.add_argument("root")
    p.set_defaults(func=_data_summary)
    _add_realtime_parsers(sub, common)
    _add_tracking_parsers(sub, common)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one subcommand; bad input is one ``error: …`` line on stderr and exit code 1 (argparse's own: 2; a
    tracking store that cannot be used: 3)."""
    args = build_parser().parse_args(argv)
    handlers = [(TrackingUnavailable, "error", TRACKING_EXIT_CODE)]
    return run_reporting_errors(lambda: args.func(args), debug_requested(args.debug), handlers)


if __name__ == "__main__":
    sys.exit(main())
