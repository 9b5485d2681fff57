"""Regenerate tests/data/schemas/{raycluster,rayjob}.v1.schema.json.gz from KubeRay's CRD files:

    python tests/k8s_schemas.py ../shared/k8s-crds      # ray.io_rayclusters.yaml, ray.io_rayjobs.yaml

The tests read only the vendored files: CI has a clean clone of this repository, without ../shared.
"""

from __future__ import annotations

import gzip
import json
import sys
from pathlib import Path

import yaml

OUT = Path(__file__).resolve().parent / "data" / "schemas"
CRDS = {"raycluster": "ray.io_rayclusters.yaml", "rayjob": "ray.io_rayjobs.yaml"}


def served_v1_schema(crd_file: Path) -> dict:
    """The openAPIV3Schema of the CRD's v1 version."""
    crd = yaml.safe_load(crd_file.read_text())
    (v1,) = [v for v in crd["spec"]["versions"] if v["name"] == "v1"]
    return v1["schema"]["openAPIV3Schema"]


def main(crd_dir: str) -> None:
    for kind, name in CRDS.items():
        data = json.dumps(served_v1_schema(Path(crd_dir) / name), separators=(",", ":"), sort_keys=True).encode()
        with gzip.GzipFile(OUT / f"{kind}.v1.schema.json.gz", "wb", mtime=0) as f:
            f.write(data)
        print(f"{kind}: {len(data)} bytes of schema")


if __name__ == "__main__":
    main(sys.argv[1])
