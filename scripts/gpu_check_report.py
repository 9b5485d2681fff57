"""The JSON of scripts/gpu_check.sh: one entry per step (status, seconds, command, the end of its log) with what
the step measured — samples/s and world size of each training run, whether the resumed ZeRO-2 run ends with the
zero2 run's weights, the data pipeline's rates beside the GPU's training rate, the real-time latency.

    python scripts/gpu_check_report.py --work DIR --steps DIR/steps.tsv --out benchmarks/results/gpu_check.json
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

RUN_STEPS = {"smoke_bf16", "ddp", "zero2", "resume"}


def log_tail(path: str, lines: int = 15) -> list[str]:
    p = Path(path)
    return p.read_text(errors="replace").splitlines()[-lines:] if path and p.is_file() else []


def run_summary(run_dir: Path) -> dict:
    """samples/s, world size, epochs of a training run (its summary.json), and the distributed type it printed."""
    summary = run_dir / "summary.json"
    if not summary.is_file():
        return {}
    s = json.loads(summary.read_text())
    return {k: s.get(k) for k in ("world_size", "epochs_run", "samples_per_s", "data_wait_fraction")}


def same_weights(a: Path, b: Path) -> dict:
    """Whether two checkpoints' model weights are identical (bit for bit), and the largest difference."""
    import torch

    if not (a.is_file() and b.is_file()):
        return {"compared": False, "why": f"missing {a if not a.is_file() else b}"}
    wa = torch.load(a, map_location="cpu", weights_only=True)["model"]
    wb = torch.load(b, map_location="cpu", weights_only=True)["model"]
    diff = max(float((wa[k].float() - wb[k].float()).abs().max()) for k in wa) if wa.keys() == wb.keys() else None
    return {"compared": True, "identical": diff == 0.0, "max_abs_difference": diff}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", required=True)
    parser.add_argument("--steps", required=True)
    parser.add_argument("--out", required=True)
    parser.add_argument("--dry-run", default="0")
    parser.add_argument("--seconds", type=float, default=0.0)
    parser.add_argument("--gpus", type=int, default=0)
    args = parser.parse_args()
    work = Path(args.work)
    steps = {}
    for line in Path(args.steps).read_text().splitlines():
        name, status, seconds, log = (line.split("\t") + [""] * 4)[:4]
        cmd_file = work / f"{name}.cmd"
        entry = {
            "status": status,
            "seconds": float(seconds or 0),
            "command": cmd_file.read_text().split("\t", 1)[1].strip() if cmd_file.is_file() else None,
            "log_tail": log_tail(log),
        }
        if name in RUN_STEPS:
            entry.update(run_summary(work / name))
            log_text = Path(log).read_text(errors="replace") if log and Path(log).is_file() else ""
            entry["distributed_type"] = next(
                (t for t in ("DEEPSPEED", "MULTI_GPU", "MULTI_CPU", "NO") if f"DistributedType.{t}" in log_text), None
            )
        if name == "resume":
            entry["same_weights_as_zero2"] = same_weights(
                work / "zero2" / "checkpoints" / "last.pt", work / "resume" / "checkpoints" / "last.pt"
            )
        if name in ("data_pipeline", "realtime") and (work / f"{name}.json").is_file():
            entry["result"] = json.loads((work / f"{name}.json").read_text())
        if name == "env" and log:
            entry["reported"] = log_tail(log, 1)
        steps[name] = entry
    result = {
        "check": "gpu_check",
        "dry_run": args.dry_run == "1",
        "when": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "host": platform.node(),
        "gpus": args.gpus,
        "seconds": args.seconds,
        "ok": all(s["status"] in ("ok", "planned") or s["status"].startswith("skipped") for s in steps.values()),
        "steps": steps,
    }
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}: " + ", ".join(f"{k} {v['status']}" for k, v in steps.items()))


if __name__ == "__main__":
    main()
