"""What a new Python process of this project costs before it does any work: the CPU seconds of importing what each
kind of process imports (a training run, a sweep trial, a sweep driver, an MLflow client), each in a fresh
interpreter, the median of ``--repeats`` runs, beside the libraries under them. The test suite starts over a hundred
such processes (docs/testing.md), so this sets its floor. The loop with scipy.stats beside it shows what that
library, which validation's Spearman correlation no longer needs, would add to every training process.

    python benchmarks/process_start.py [--repeats 5] [--out benchmarks/results/process_start.json]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
from pathlib import Path

from _results import write_result

#: (what, the modules a fresh process imports): our processes first, then the libraries they stand on.
IMPORTS = [
    ("python itself", ""),
    ("train.py's loop (pico_dist.train.loop)", "pico_dist.train.loop"),
    ("a sweep trial (the loop, Ray Tune and Train, MLflow)", "pico_dist.train.loop, ray.tune, ray.train, mlflow"),
    ("a sweep driver (pico_dist.sweep.driver, Ray Tune, MLflow)", "pico_dist.sweep.driver, ray.tune, mlflow"),
    ("torch", "torch"),
    ("torch + torchvision", "torch, torchvision"),
    ("mlflow", "mlflow"),
    ("ray.tune", "ray.tune"),
    ("train.py's loop with scipy.stats (which its validation no longer imports)", "pico_dist.train.loop, scipy.stats"),
]

#: What a fresh interpreter runs after its imports: print the CPU seconds (user + system) it spent, start-up included.
PRINT_CPU_S = "import os\nt = os.times()\nprint(t.user + t.system)"


def cpu_s(modules: str) -> float:
    code = (f"import {modules}\n" if modules else "") + PRINT_CPU_S
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    return float(out.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="fresh processes per row (the median is kept)")
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "process_start.json"))
    args = parser.parse_args()
    rows = []
    for what, modules in IMPORTS:
        samples = sorted(cpu_s(modules) for _ in range(args.repeats))
        rows.append({"what": what, "imports": modules, "cpu_s": round(statistics.median(samples), 2),
                     "cpu_s_min": round(samples[0], 2), "cpu_s_max": round(samples[-1], 2)})  # fmt: skip
        print(f"{rows[-1]['cpu_s']:6.2f} CPU-s  {what}", file=sys.stderr)
    write_result(
        {
            "what": "CPU seconds of a fresh Python process importing what each kind of this project's processes "
            "imports (median of the repeats; the interpreter's own start included)",
            "repeats": args.repeats,
            "python": sys.version.split()[0],
            "rows": rows,
        },
        args.out,
    )


if __name__ == "__main__":
    main()
