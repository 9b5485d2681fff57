"""Latency of the real-time path: PyTorch full and decoder-free, ONNX Runtime fp32 and INT8, and the whole path.

For each configuration (the paper's ResNet-50 at 224 px, random init; the demo's ResNet-18 at 128 px, its trained
export when ``runs/demo/export`` exists, else random init), at batch 1 and 8, on ``--threads`` threads:
- ``torch_full``: `PICO.forward` (encoder, decoder, all heads), fp32, inference mode;
- ``torch_decoder_free``: `PICO.forward_pose` (the paper's real-time path in PyTorch);
- ``ort_fp32`` / ``ort_int8``: the exported pose graph (`pico-dist export`; INT8: static QDQ, per-channel, calibrated
  on TRAIN crops) on onnxruntime's CPU provider (and CUDA's when a GPU is present);
- ``end_to_end_int8`` / ``end_to_end_fp32``: image file in, pose out — PNG decoding, detector, crop, pose graph and
  decoding (`pico_dist.infer.PoseRuntime`); at batch 8 as `pico-dist infer` streams it (frames decoded by two
  threads ahead of the networks).
The variants run interleaved, one round each in turn, so that load from other work on the machine affects all of them
alike: compare the ratios within a run. Per-frame latency = batch time / batch; FPS = batch / median batch time.

    python benchmarks/latency.py [--configs paper demo] [--threads 2] [--rounds 20] [--out results/latency.json]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from _results import write_result

from pico_dist.detect.detector import DetectorConfig, save_detector
from pico_dist.detect.model import JointSegNet
from pico_dist.export.pipeline import ExportOptions, export_checkpoint
from pico_dist.infer.frames import image_files, image_frames, read_frame
from pico_dist.infer.run import InferOptions, InferReport, run_frames
from pico_dist.infer.runtime import PoseRuntime
from pico_dist.infer.session import available_providers, ort_session, run_pose
from pico_dist.infer.spec import ModelSpec, read_spec
from pico_dist.models import PICO
from pico_dist.train.checkpoint import save_checkpoint
from pico_dist.train.config import load_config
from pico_dist.train.model_state import load_trained_model

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = {"paper": ("resnet50", 224), "demo": ("resnet18", 128)}
DEMO_EXPORT = ROOT / "runs" / "demo" / "export"


def interleaved(fns: dict[str, Callable[[], object]], rounds: int, warmup: int = 2) -> dict[str, list[float]]:
    """Seconds per call of each function, one call of each in turn per round (after ``warmup`` rounds)."""
    times: dict[str, list[float]] = {k: [] for k in fns}
    for r in range(warmup + rounds):
        for k, fn in fns.items():
            start = time.perf_counter()
            fn()
            if r >= warmup:
                times[k].append(time.perf_counter() - start)
    return times


def summary(times: list[float], frames: int) -> dict[str, float]:
    """Per-frame latency (ms, median and p95 of the batch time / frames) and FPS (frames / median batch time)."""
    med = statistics.median(times)
    return {
        "batch_ms_median": 1e3 * med,
        "per_frame_ms_median": 1e3 * med / frames,
        "per_frame_ms_p95": 1e3 * float(np.percentile(times, 95)) / frames,
        "fps": frames / med,
        "rounds": len(times),
    }


def random_export(encoder: str, size: int, data: Path, work: Path, threads: int) -> Path:
    """A random-init PICO and detector exported as `pico-dist export` does (INT8 calibrated on 32 TRAIN crops)."""
    cfg = load_config(None, [f"data.root={data}", f"model.encoder={encoder}", f"data.image_size={size}",
                             "data.square=true", f"data.cache_dir={work / 'cache'}"])  # fmt: skip
    torch.manual_seed(0)
    ckpt = save_checkpoint(work / "best.pt", {"model": PICO(encoder).state_dict(), "config": cfg.to_dict()})
    det = save_detector(work / "detector.pt", JointSegNet(DetectorConfig().width), DetectorConfig(), {})
    opts = ExportOptions(
        detector=str(det), int8=True, parity_frames=4, calibration_frames=32, threads=threads, progress=False
    )
    return export_checkpoint(ckpt, work / "export", opts).model_dir


def network_fns(model: PICO, spec: ModelSpec, model_dir: Path, batch: int, threads: int, providers: list[str]):
    """The four network-only variants on one random batch of crops (PyTorch on the GPU with the CUDA provider)."""
    device = "cuda" if providers[0] == "CUDAExecutionProvider" else "cpu"
    x = torch.randn(batch, 3, spec.image_size, spec.image_size)
    xn, x, model = x.numpy(), x.to(device), model.to(device)
    sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)
    fp32 = ort_session(model_dir / spec.pose_file, threads, providers)
    int8 = ort_session(model_dir / spec.pose_int8_file, threads, providers)
    return {
        "torch_full": lambda: (model(x), sync()),
        "torch_decoder_free": lambda: (model.forward_pose(x), sync()),
        "ort_fp32": lambda: run_pose(fp32, xn),
        "ort_int8": lambda: run_pose(int8, xn),
    }


def end_to_end_fn(runtime: PoseRuntime, files: list[Path], batch: int, per_round: int) -> Callable[[], None]:
    """One round: ``per_round`` image files -> poses; batch 1 reads and estimates one frame at a time (latency),
    batch > 1 streams them as `pico-dist infer` does."""
    cursor = {"i": 0}

    def take(n: int) -> list[Path]:
        out = [files[(cursor["i"] + k) % len(files)] for k in range(n)]
        cursor["i"] += n
        return out

    if batch == 1:
        return lambda: runtime.estimate([read_frame(take(1)[0]).rgb])
    opts = InferOptions(batch_size=batch, draw=False, progress=False)
    return lambda: run_frames(runtime, image_frames(take(per_round)), lambda f, e: None, InferReport("", ""), opts)


def bench_config(name: str, data: Path, work: Path, threads: int, rounds: int, providers: list[str]) -> dict:
    encoder, size = CONFIGS[name]
    trained = name == "demo" and (DEMO_EXPORT / "model.json").is_file()
    model_dir = DEMO_EXPORT if trained else random_export(encoder, size, data, work / name, threads)
    spec = read_spec(model_dir)
    model, _, _ = load_trained_model(spec.checkpoint)
    files = image_files(data / "LND" / "TEST" / "image")
    out: dict = {"encoder": encoder, "image_size": size, "weights": "trained (runs/demo)" if trained else "random"}
    for batch, n_rounds in ((1, rounds), (8, max(3, rounds // 4))):
        per_round = 4 * batch if batch > 1 else 1
        fns = network_fns(model, spec, model_dir, batch, threads, providers)
        for precision in ("int8", "fp32"):
            runtime = PoseRuntime(model_dir, precision, threads, providers)
            fns[f"end_to_end_{precision}"] = end_to_end_fn(runtime, files, batch, per_round)
        with torch.inference_mode():
            times = interleaved(fns, n_rounds)
        frames = {k: (per_round if k.startswith("end_to_end") else batch) for k in fns}
        out[f"batch_{batch}"] = {k: summary(v, frames[k]) for k, v in times.items()}
        out[f"batch_{batch}"]["ratios"] = ratios(out[f"batch_{batch}"])
    return out


def ratios(r: dict) -> dict[str, float]:
    f = {k: v["per_frame_ms_median"] for k, v in r.items()}
    return {
        "ort_fp32_vs_torch_full": f["torch_full"] / f["ort_fp32"],
        "ort_fp32_vs_torch_decoder_free": f["torch_decoder_free"] / f["ort_fp32"],
        "ort_int8_vs_ort_fp32": f["ort_fp32"] / f["ort_int8"],
        "torch_decoder_free_vs_full": f["torch_full"] / f["torch_decoder_free"],
    }


LABELS = {
    "torch_full": "PyTorch, full forward",
    "torch_decoder_free": "PyTorch, decoder-free",
    "ort_fp32": "ORT fp32 (dynamo export)",
    "ort_int8": "ORT INT8 (static QDQ, per-channel)",
    "end_to_end_fp32": "end to end, fp32: image file in, pose out (detector included)",
    "end_to_end_int8": "end to end, INT8: image file in, pose out (detector included)",
}


def markdown_table(result: dict, provider: str = "CPUExecutionProvider") -> str:
    """The table it prints: per configuration and variant, per-frame median / p95 ms and FPS at batch 1 and 8."""
    rows = ["| config | path | batch 1: median / p95 ms | FPS | batch 8: median / p95 ms a frame | FPS |"]
    rows.append("|---|---|---:|---:|---:|---:|")
    for c in result["providers"][provider].values():
        name = f"{c['encoder']} {c['image_size']} px ({c['weights']})"
        for k, label in LABELS.items():
            b1, b8 = c["batch_1"][k], c["batch_8"][k]
            rows.append(
                f"| {name} | {label} | {b1['per_frame_ms_median']:.1f} / {b1['per_frame_ms_p95']:.1f} | "
                f"{b1['fps']:.1f} | {b8['per_frame_ms_median']:.1f} / {b8['per_frame_ms_p95']:.1f} | {b8['fps']:.1f} |"
            )
    return "\n".join(rows)


def demo_data(tmp: Path) -> Path:
    """data/demo when `make demo` wrote it, else a small synthetic set (24 TRAIN, 16 TEST frames) under ``tmp``."""
    root = ROOT / "data" / "demo"
    if (root / "LND" / "TEST").is_dir():
        return root
    from pico_dist.synth.generator import generate_dataset

    counts = {"TRAIN": 24, "TEST": 16, "TEST_OCC": 0}
    return generate_dataset(tmp / "data", tools=("LND",), counts=counts, progress=False)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    parser.add_argument("--threads", type=int, default=2, help="torch and onnxruntime intra-op threads")
    parser.add_argument("--rounds", type=int, default=20, help="timed rounds at batch 1 (batch 8: a quarter)")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "latency.json"))
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    tmp = tempfile.TemporaryDirectory()
    data = demo_data(Path(tmp.name))
    cpu = {"CPUExecutionProvider": ["CPUExecutionProvider"]}
    provider_sets = cpu | ({"CUDAExecutionProvider": available_providers()} if len(available_providers()) > 1 else {})
    result = {
        "threads": args.threads,
        "data": str(data),
        "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(), "torch": torch.__version__},
        "load_average_before": os.getloadavg(),
        "providers": {},
    }
    with tmp:
        for provider, providers in provider_sets.items():
            result["providers"][provider] = {
                name: bench_config(name, data, Path(tmp.name), args.threads, args.rounds, providers)
                for name in args.configs
            }
    result["load_average_after"] = os.getloadavg()
    write_result(result, args.out)
    print(markdown_table(result))


if __name__ == "__main__":
    main()
