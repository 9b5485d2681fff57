"""The detector and the pose graph one after the other, with onnxruntime's spinning threads on and off, as JSON.

`pico_dist.infer.session.ort_session` turns spinning off (``session.intra_op.allow_spinning=0``): with it on, the
threads of the session that just ran spin on for a while and take the cores from the next one. This benchmark
measures what that costs the real-time path's pair: a random-init ResNet-50 at 224 px exported as `pico-dist export`
does (INT8) with its detector, on ``--threads`` threads, at batch 1 and 8; per setting, the pair's time and each
session's share (detector, then pose graph), and the INT8 pose graph alone. The two settings run in alternating
blocks (spinning threads would otherwise steal from the other setting's sessions too), ``BLOCKS`` of each, each
block's variants interleaved: compare the ratios within a run.

    python benchmarks/ort_spinning.py [--threads 2] [--rounds 30] [--out benchmarks/results/ort_spinning.json]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from _results import write_result
from latency import ROOT, demo_data, interleaved, random_export, summary

from pico_dist.infer.session import ort_session
from pico_dist.infer.spec import read_spec

WARMUP = 2  # untimed rounds at the start of each block
BLOCKS = 3  # alternating blocks of each setting


def pair_fns(
    model_dir: Path, batch: int, threads: int, spinning: bool
) -> tuple[dict[str, Callable[[], object]], dict[str, list[float]]]:
    """The detector then the INT8 pose graph (the pair), and the pose graph alone, on random inputs; and the lists
    the pair appends each session's seconds to."""
    spec = read_spec(model_dir)
    det = ort_session(model_dir / spec.detector.file, threads, ["CPUExecutionProvider"], spinning=spinning)
    pose = ort_session(model_dir / spec.pose_int8_file, threads, ["CPUExecutionProvider"], spinning=spinning)
    rng = np.random.default_rng(0)
    d = spec.detector
    frames = {det.get_inputs()[0].name: rng.integers(0, 255, (batch, d.input_height, d.input_width, 3), np.uint8)}
    crops = {pose.get_inputs()[0].name: rng.standard_normal((batch, 3, spec.image_size, spec.image_size), np.float32)}
    shares: dict[str, list[float]] = {"detector": [], "pose": []}

    def pair() -> None:
        start = time.perf_counter()
        det.run(None, frames)
        middle = time.perf_counter()
        pose.run(None, crops)
        shares["detector"].append(middle - start)
        shares["pose"].append(time.perf_counter() - middle)

    tag = "spin" if spinning else "no_spin"
    return {f"pair_{tag}": pair, f"pose_alone_{tag}": lambda: pose.run(None, crops)}, shares


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=30, help="timed rounds at batch 1 (batch 8: a third)")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "ort_spinning.json"))
    args = parser.parse_args()
    result: dict = {"threads": args.threads, "cpu_count": os.cpu_count(), "load_average_before": os.getloadavg()}
    with tempfile.TemporaryDirectory() as tmp:
        model_dir = random_export("resnet50", 224, demo_data(Path(tmp)), Path(tmp) / "paper", args.threads)
        for batch, rounds in ((1, args.rounds), (8, max(BLOCKS, args.rounds // 3))):
            settings = {tag: pair_fns(model_dir, batch, args.threads, tag == "spin") for tag in ("spin", "no_spin")}
            times: dict[str, list[float]] = {}
            for _ in range(BLOCKS):
                for fns, _shares in settings.values():
                    for k, v in interleaved(fns, rounds // BLOCKS, WARMUP).items():
                        times.setdefault(k, []).extend(v)
            out = {k: summary(v, batch) for k, v in times.items()}
            for tag, (_fns, shares) in settings.items():  # each block's warm-up rounds are in the shares too
                out[f"pair_{tag}"] |= {f"{k}_ms_median": 1e3 * float(np.median(v)) for k, v in shares.items()}
            out["pair_spin_vs_no_spin"] = out["pair_spin"]["batch_ms_median"] / out["pair_no_spin"]["batch_ms_median"]
            result[f"batch_{batch}"] = out
    result["load_average_after"] = os.getloadavg()
    write_result(result, args.out)


if __name__ == "__main__":
    main()
