"""Shared fixtures: a small data set written the way the organisers ship SurgRIPE (not by our generator)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import settings
from scipy.spatial.transform import Rotation

from pico_dist.constants import official_K

# Property tests: random examples while developing, a fixed (derandomised) set in CI so that a run is repeatable.
settings.register_profile("pico", max_examples=60, deadline=None, derandomize=os.environ.get("CI") == "true")
settings.load_profile("pico")

ROOT = Path(__file__).resolve().parents[1]

OPENCV_CONFIG = """%YAML:1.0
---
cam:
   camera_matrix: !!opencv-matrix
      rows: 3
      cols: 3
      dt: d
      data: [ {fx}, 0., {cx}, 0., {fy}, {cy}, 0., 0., 1. ]
   dist_coeff: null
dataset:
   3d_model: joint.npy
"""


def box_points(n: int, seed: int, size_mm=(12.0, 5.0, 4.0)) -> np.ndarray:
    """(n,3) points filling a box centred at the model origin, mm."""
    return np.random.default_rng(seed).uniform(-0.5, 0.5, size=(n, 3)) * np.asarray(size_mm)


def organisers_pose(rng: np.random.Generator, frame: int) -> np.ndarray:
    """A (3,4) pose in front of the camera; x encodes the frame index so pairing can be checked."""
    R = Rotation.random(random_state=rng).as_matrix()
    t = np.array([-20.0 + frame, rng.uniform(-10, 10), rng.uniform(80, 140)])
    return np.concatenate([R, t[:, None]], axis=1)


def projected_mask(points: np.ndarray, pose: np.ndarray, K: np.ndarray, size=(960, 540)) -> np.ndarray:
    """Binary (H,W) mask: points splatted to their pixels, closed."""
    cam = points @ pose[:, :3].T + pose[:, 3]
    uv = cam @ K.T
    uv = np.rint(uv[:, :2] / uv[:, 2:]).astype(int)
    m = np.zeros(size[::-1], np.uint8)
    ok = (uv[:, 0] >= 0) & (uv[:, 0] < size[0]) & (uv[:, 1] >= 0) & (uv[:, 1] < size[1])
    m[uv[ok, 1], uv[ok, 0]] = 255
    return cv2.morphologyEx(m, cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8))


def write_organisers_layout(
    root: Path, tool: str = "LND", splits=("TRAIN", "TEST"), n: int = 12, seed: int = 0
) -> Path:
    """Write <root>/<tool>/<split>/ with plain integer names, 3x4 poses, OpenCV-style config.yaml."""
    K = official_K(tool) if tool in ("LND", "MBF") else official_K("LND")
    points = box_points(4000, seed)
    rng = np.random.default_rng(seed)
    for split in splits:
        d = root / tool / split
        for sub in ("image", "mask", "pose"):
            (d / sub).mkdir(parents=True, exist_ok=True)
        np.save(d / "joint.npy", points)
        (d / "config.yaml").write_text(OPENCV_CONFIG.format(fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2]))
        for i in range(n):
            pose = organisers_pose(rng, i)
            mask = projected_mask(points, pose, K)
            img = rng.integers(0, 255, (540, 960, 3), dtype=np.uint8)
            img[mask > 0] = (200, 200, 210)
            cv2.imwrite(str(d / "image" / f"{i}.png"), img)
            cv2.imwrite(str(d / "mask" / f"{i}.png"), mask)
            np.save(d / "pose" / f"{i}.npy", pose)
    return root


@pytest.fixture(scope="session")
def organisers_root(tmp_path_factory) -> Path:
    return write_organisers_layout(tmp_path_factory.mktemp("organisers"))


@pytest.fixture(scope="session")
def synth_root(tmp_path_factory) -> Path:
    """A small synthetic data set (LND: 16 TRAIN, 4 TEST, 4 TEST_OCC frames) from our generator."""
    from pico_dist.synth.generator import generate_dataset

    root = tmp_path_factory.mktemp("synth")
    return generate_dataset(root, tools=("LND",), counts={"TRAIN": 16, "TEST": 4, "TEST_OCC": 4}, progress=False)


def smoke_command(data: Path, out: Path, *overrides: str, launcher: list[str] | None = None) -> list[str]:
    """`train.py --config configs/smoke.yaml` on ``data`` into ``out`` (a pseudo-depth cache beside it)."""
    return [
        *(launcher or [sys.executable]),
        str(ROOT / "train.py"),
        "--config",
        str(ROOT / "configs" / "smoke.yaml"),
        f"data.root={data}",
        f"train.output_dir={out}",
        f"data.cache_dir={out.parent / 'cache'}",
        *overrides,
    ]


def accelerate_launch(processes: int, port: int) -> list[str]:
    """`accelerate launch` on this CPU machine with `processes` ranks (gloo DDP when > 1)."""
    cmd = [
        str(Path(sys.executable).parent / "accelerate"),
        "launch",
        "--num_processes",
        str(processes),
        "--num_machines",
        "1",
        "--mixed_precision",
        "no",
        "--dynamo_backend",
        "no",
        "--main_process_port",
        str(port),
    ]
    return cmd + (["--multi_gpu"] if processes > 1 else [])


def run(cmd: list[str], cwd: Path, timeout: int = 600, env: dict | None = None) -> subprocess.CompletedProcess:
    """Run a command (one intra-op thread per process) and assert it succeeded, showing its output if not."""
    full_env = {**os.environ, "OMP_NUM_THREADS": "1", **(env or {})}
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=full_env)
    assert proc.returncode == 0, f"{' '.join(cmd)}\nSTDOUT\n{proc.stdout[-3000:]}\nSTDERR\n{proc.stderr[-5000:]}"
    return proc
