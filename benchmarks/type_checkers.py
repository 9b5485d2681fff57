"""The type checker of `make typecheck`, measured: mypy (the project's ``[tool.mypy]``, cold with an empty cache,
then warm with the cache that run left) and pyright (its default basic mode, which keeps no cache) on pico_dist/:
errors found and wall seconds of each, as JSON. pyright's pip wrapper runs on Node.js and downloads a Node when none
is on the PATH (``node_on_path`` says which this run had); pyright is not in the dev extra (``pip install pyright``).

    nice -n 10 python benchmarks/type_checkers.py [--out benchmarks/results/type_checkers.json]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

from _results import ROOT, write_result

TARGET = "pico_dist"


def timed(cmd: list[str]) -> tuple[subprocess.CompletedProcess, float]:
    """The finished command and its wall seconds (one decimal)."""
    start = time.perf_counter()
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    return done, round(time.perf_counter() - start, 1)


def mypy_run(cache_dir: str) -> dict:
    done, wall_s = timed([sys.executable, "-m", "mypy", "--cache-dir", cache_dir, TARGET])
    if done.returncode not in (0, 1):  # 1: errors found; anything else: mypy itself failed
        raise RuntimeError(f"mypy exited with {done.returncode}: {done.stderr or done.stdout}")
    errors = [line for line in done.stdout.splitlines() if ": error: " in line]
    return {"errors": len(errors), "files_with_errors": len({e.split(":")[0] for e in errors}), "wall_s": wall_s}


def pyright_run() -> dict:
    done, wall_s = timed([sys.executable, "-m", "pyright", "--outputjson", "--pythonpath", sys.executable, TARGET])
    try:
        report = json.loads(done.stdout)
    except ValueError as e:
        raise RuntimeError(f"pyright exited with {done.returncode}: {done.stderr or done.stdout}") from e
    summary = report["summary"]
    return {
        "version": report["version"],
        "errors": summary["errorCount"],
        "warnings": summary["warningCount"],
        "files_checked": summary["filesAnalyzed"],
        "wall_s": wall_s,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "type_checkers.json"))
    args = parser.parse_args()
    version = subprocess.run([sys.executable, "-m", "mypy", "--version"], capture_output=True, text=True).stdout
    with tempfile.TemporaryDirectory() as cache:  # cold: an empty cache; warm: the one the cold run left
        cold, warm = mypy_run(cache), mypy_run(cache)
    mypy = {
        "version": re.sub(r"^mypy\s+", "", version.strip()),
        "config": "[tool.mypy] of pyproject.toml",
        "errors": cold["errors"],
        "files_with_errors": cold["files_with_errors"],
        "cold_wall_s": cold["wall_s"],
        "warm_wall_s": warm["wall_s"],
    }
    pyright = pyright_run()
    write_result(
        {
            "benchmark": "type_checkers",
            "load_avg_1min_at_end": round(os.getloadavg()[0], 2),
            "target": f"{TARGET}/",
            "chosen": "mypy",
            "mypy": mypy,
            "pyright": {**pyright, "mode": "basic (no config)", "node_on_path": shutil.which("node") is not None},
        },
        args.out,
    )


if __name__ == "__main__":
    main()
