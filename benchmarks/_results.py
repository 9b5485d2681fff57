"""Writing a benchmark's result: JSON under benchmarks/results/, echoed to stdout."""

from __future__ import annotations

import json
from pathlib import Path


def write_result(result: dict, out: str | Path) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))
    return out
