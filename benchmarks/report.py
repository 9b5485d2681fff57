"""Print the benchmark tables (markdown) from benchmarks/results/*.json (docs/running-benchmarks.md; the docs'
generated benchmarks page shows every file)."""

from __future__ import annotations

import json
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def load(name: str) -> dict | None:
    p = RESULTS / f"{name}.json"
    return json.loads(p.read_text()) if p.is_file() else None


def model_table(step: dict) -> str:
    rows = [
        "| encoder | input | parameters (full / decoder-free) | GFLOPs (full / decoder-free) |",
        "|---|---|---|---|",
    ]
    for c in step["configs"].values():
        rows.append(
            f"| {c['encoder']} | {c['image_size']} px | {c['parameters_full'] / 1e6:.1f} M / "
            f"{c['parameters_pose_path'] / 1e6:.1f} M | {c['gflops_full']:.2f} / {c['gflops_pose_path']:.2f} |"
        )
    return "\n".join(rows)


def init_table(step: dict) -> str:
    c = step["configs"].get("paper") or next(iter(step["configs"].values()))
    terms = c["initial_loss_terms"]
    head = "| " + " | ".join(terms) + " |"
    return "\n".join([head, "|" + "---|" * len(terms), "| " + " | ".join(f"{v:.3f}" for v in terms.values()) + " |"])


def step_table(step: dict) -> str:
    configs = step["configs"]
    presets = list(next(iter(configs.values()))["step_s"])
    rows = [
        "| preset | "
        + " | ".join(f"{c['encoder']} {c['image_size']} px, batch {c['batch_size']}" for c in configs.values())
        + " |",
        "|---|" + "---|" * len(configs),
    ]
    for p in presets:
        rows.append(f"| {p} | " + " | ".join(f"{c['step_s'][p]:.2f} s" for c in configs.values()) + " |")
    for label, key, fmt in (
        ("forward, full (eval)", "forward_full_s", "{:.3f} s"),
        ("forward, decoder-free", "forward_pose_only_s", "{:.3f} s"),
        ("decoder-free speed-up", "pose_only_speedup", "{:.2f}x"),
        ("hull projection term / `full` step", "projection_hull_fraction_of_full_step", "{:.1%}"),
        ("soft projection term (fwd+bwd) / `full-soft` step", "projection_soft_fraction_of_full_soft_step", "{:.1%}"),
    ):
        rows.append(f"| {label} | " + " | ".join(fmt.format(c[key]) for c in configs.values()) + " |")
    return "\n".join(rows)


def main() -> None:
    data, step, tp = load("data_pipeline"), load("step_cost"), load("train_throughput")
    if step:
        print("Model:\n" + model_table(step) + "\n\nInitial loss terms:\n" + init_table(step))
        print("\nStep cost (CPU, forward + backward + Adam step; median):\n" + step_table(step))
    if data:
        print(
            f"\nData pipeline ({data['frames']} frames): synthetic generation {data['synth_frames_per_s_1_worker']:.1f}"
            f" frames/s with 1 worker, {data['synth_frames_per_s_2_workers']:.1f} with 2 "
            f"(1,000 frames in {data['synth_seconds_for_1000_frames_2_workers']:.0f} s); Dataset "
            f"{data['dataset_samples_per_s_cold_cache']:.0f} samples/s with a cold pseudo-depth cache, "
            f"{data['dataset_samples_per_s_warm_cache']:.0f} warm ({data['dataset_warm_vs_cold_speedup']:.2f}x)."
        )
        if "cached_samples_per_s_per_worker_augmented" in data:
            fast = data["cached_batch_rates_per_worker_augmented"]["fastest_tenth"]
            print(
                f"Frame cache (224 px, jitter + roll; load average {data['load_average'][0]:.1f}): per worker "
                f"{data['cached_samples_per_s_per_worker_augmented']:.0f} samples/s (fastest tenth of batches "
                f"{fast:.0f}), DataLoader with 1 worker {data['dataloader_1_worker_samples_per_s_augmented']:.0f}; "
                f"batched photometric {data['photometric_batch_ms_per_batch_of_8']:.0f} ms per 8 on {data['device']};"
                f" the model trains {data['model_train_samples_per_s']:.2f} samples/s there."
            )
    if tp:
        r1, r2 = tp["runs"]["1_process"], tp["runs"]["2_process"]
        print(
            f"\nTraining throughput ({tp['config']['encoder']} {tp['config']['image_size']} px, batch "
            f"{tp['config']['batch_size_per_process']} per process): 1 process {r1['samples_per_s']:.1f} samples/s "
            f"(data wait {r1['data_wait_fraction']:.1%}), 2 processes {r2['samples_per_s']:.1f} samples/s (data wait "
            f"{r2['data_wait_fraction']:.1%}), ratio {tp['speedup_2_vs_1_process']:.2f}."
        )


if __name__ == "__main__":
    main()
