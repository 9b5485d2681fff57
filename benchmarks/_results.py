"""Writing a benchmark's result: JSON under benchmarks/results/, echoed to stdout; the facts every result carries
(the CPU features that set its speed, the commit it ran at)."""

from __future__ import annotations

import json
import os
import platform
import subprocess
from datetime import UTC, datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: The CPU features that set the training speed here (bf16 autocast needs AVX512-BF16 or AMX).
SPEED_FLAGS = frozenset({"avx2", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile"})


def cpu_flags() -> list[str]:
    """The `SPEED_FLAGS` this CPU has (empty where /proc/cpuinfo is not there)."""
    try:
        flags = Path("/proc/cpuinfo").read_text().split("flags")[1].splitlines()[0].split()
    except (OSError, IndexError):
        return []
    return sorted(f for f in flags if f in SPEED_FLAGS)


def commit() -> str:
    """The checked-out commit, ``+dirty`` when the work tree differs from it (results files aside: a result written
    earlier changes no code that is measured)."""

    def git(*a: str) -> str:
        return subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True).stdout.strip()

    dirty = git("status", "--porcelain", "--untracked-files=no", "--", ".", ":!benchmarks/results")
    return git("rev-parse", "--short", "HEAD") + ("+dirty" if dirty else "")


def facts() -> dict[str, str | list[str]]:
    """What every result is read with: the machine, the date (UTC), the commit and the CPU's `SPEED_FLAGS`."""
    return {
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs",
        "date": datetime.now(UTC).strftime("%Y-%m-%d"),
        "commit": commit(),
        "cpu_flags": cpu_flags(),
    }


def write_result(result: dict, out: str | Path) -> Path:
    """Write ``result`` with the `facts` it does not state itself (a benchmark may describe its machine more
    closely) to ``out`` as JSON, and echo it."""
    result = {**facts(), **result}
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))
    return out
