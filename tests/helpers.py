"""Helpers shared by the tests (import them: ``from helpers import ...``); the fixtures live in conftest.py.

Data in the organisers' layout, projected/splatted masks and their IoU, rotations, and the subprocess helpers:
the `train.py` smoke command, `accelerate launch` on a free port, running a command that must succeed or fail.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pico_dist.constants import official_K
from pico_dist.tracking.server import free_port  # noqa: F401 - the tests' ports, never one handed out twice

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent

#: The pytest-xdist group that one worker runs in turn: the Ray tests that take fixed ports (the on-prem cluster's
#: sshd on 22, `ray start --head` on Ray's default ports) and those that run a smoke grid (`sweeps/ablation.py
#: --smoke` and the driver-kill grid), whose checkpoints take a few GB of disk each (every trial's `last.pt` and
#: `best.pt`, and Tune's copy of them). The smaller sweep tests run beside them.
RAY_GROUP = "ray"


def one_worker(module: str) -> pytest.MarkDecorator:
    """The mark that runs a module's tests on one xdist worker (``pytestmark = one_worker(__name__)``): a
    module-scoped fixture that takes seconds to build (a server, a generated data set) is then built once, not once
    per worker."""
    return pytest.mark.xdist_group(f"module-{module}")


#: The files of an ablation report (`pico_dist.sweep.report.write_report`), as an uninterrupted sweep writes them.
REPORT_FILES = (
    "ablation.md",
    "ablation.csv",
    "ablation_verdicts.json",
    "ablation.png",
    "ablation_report.json",
    "ablation_records.json",
)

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


# ---------------------------------------------------------------------------------------------------- geometry


def random_rotations(seed: int | np.random.Generator, n: int = 1) -> np.ndarray:
    """(n,3,3) uniformly random rotations (float64), reproducible from ``seed``."""
    return Rotation.random(n, random_state=seed).as_matrix()


def rot_z(deg: float) -> np.ndarray:
    """(3,3) rotation by ``deg`` degrees about the z axis (float64)."""
    return Rotation.from_euler("z", deg, degrees=True).as_matrix()


def projected_pixels(points: np.ndarray, pose: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Model points (M,3) mm under pose (3,4) projected with K (3,3) to their nearest pixel: (M,2) int (u, v)."""
    cam = points @ pose[:, :3].T + pose[:, 3]
    uv = cam @ K.T
    return np.rint(uv[:, :2] / uv[:, 2:]).astype(np.int64)


def splat_mask(
    points: np.ndarray, pose: np.ndarray, K: np.ndarray, size: tuple[int, int] = (960, 540), close_px: int = 5
) -> np.ndarray:
    """Silhouette (H,W) bool of model points under pose: nearest-pixel splat, then a ``close_px`` closing."""
    W, H = size
    uv = projected_pixels(points, pose, K)
    ok = (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
    m = np.zeros((H, W), np.uint8)
    m[uv[ok, 1], uv[ok, 0]] = 1
    return cv2.morphologyEx(m, cv2.MORPH_CLOSE, np.ones((close_px, close_px), np.uint8)).astype(bool)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean masks (0 when both are empty)."""
    return float((a & b).sum() / max((a | b).sum(), 1))


# ---------------------------------------------------------------------------------------------------- data


def box_points(n: int, seed: int, size_mm=(12.0, 5.0, 4.0)) -> np.ndarray:
    """(n,3) points filling a box centred at the model origin, mm."""
    return np.random.default_rng(seed).uniform(-0.5, 0.5, size=(n, 3)) * np.asarray(size_mm)


def organisers_pose(rng: np.random.Generator, frame: int) -> np.ndarray:
    """A (3,4) pose in front of the camera; x encodes the frame index so pairing can be checked."""
    R = random_rotations(rng)[0]
    t = np.array([-20.0 + frame, rng.uniform(-10, 10), rng.uniform(80, 140)])
    return np.concatenate([R, t[:, None]], axis=1)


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
            mask = splat_mask(points, pose, K).astype(np.uint8) * 255
            img = rng.integers(0, 255, (540, 960, 3), dtype=np.uint8)
            img[mask > 0] = (200, 200, 210)
            cv2.imwrite(str(d / "image" / f"{i}.png"), img)
            cv2.imwrite(str(d / "mask" / f"{i}.png"), mask)
            np.save(d / "pose" / f"{i}.npy", pose)
    return root


def write_someone_elses_set(root: Path) -> Path:
    """A folder holding files nobody here wrote (an MBF set, say), that a refused write must leave byte-identical."""
    (root / "MBF" / "TRAIN" / "pose").mkdir(parents=True)
    (root / "MBF" / "TRAIN" / "pose" / "0.npy").write_bytes(b"their pose")
    (root / "notes.txt").write_text("keep me\n")
    return root


def tree_digest(root: Path) -> dict[str, str]:
    """Every file under root -> sha256 of its bytes (names relative to root)."""
    files = [p for p in sorted(root.rglob("*")) if p.is_file()]
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


# ---------------------------------------------------------------------------------------------------- commands


def smoke_command(data: Path, out: Path, *overrides: str, launcher: list[str] | None = None) -> list[str]:
    """`train.py --config configs/smoke.yaml` on ``data`` into ``out`` (a pseudo-depth cache beside it)."""
    return [
        *(launcher or [sys.executable]),
        str(ROOT / "train.py"),
        "--config",
        str(ROOT / "configs" / "smoke.yaml"),
        f"data.root={data}",
        f"train.output.dir={out}",
        f"data.cache_dir={out.parent / 'cache'}",
        *overrides,
    ]


def accelerate_with_config(config: str) -> list[str]:
    """`accelerate launch --config_file configs/accelerate/<config>`, the options after it to add."""
    return [str(BIN / "accelerate"), "launch", "--config_file", str(ROOT / "configs" / "accelerate" / config)]


def accelerate_launch(processes: int, port: int | None = None, quiet: bool = False) -> list[str]:
    """`accelerate launch` on this CPU machine with `processes` ranks (gloo DDP when > 1), on a free port."""
    cmd = [
        str(BIN / "accelerate"),
        "launch",
        *(["--quiet"] if quiet else []),
        "--num_processes",
        str(processes),
        "--num_machines",
        "1",
        "--mixed_precision",
        "no",
        "--dynamo_backend",
        "no",
        "--main_process_port",
        str(port or free_port()),
    ]
    return cmd + (["--multi_gpu"] if processes > 1 else [])


def _run(cmd: list[str], cwd: Path, timeout: int, env: dict | None) -> subprocess.CompletedProcess:
    full_env = {**os.environ, "OMP_NUM_THREADS": "1", **(env or {})}
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=full_env)


def _shown(cmd: list[str], proc: subprocess.CompletedProcess) -> str:
    return f"{' '.join(cmd)}\nrc {proc.returncode}\nSTDOUT\n{proc.stdout[-3000:]}\nSTDERR\n{proc.stderr[-5000:]}"


def run(cmd: list[str], cwd: Path, timeout: int = 600, env: dict | None = None) -> subprocess.CompletedProcess:
    """Run a command (one intra-op thread per process) and assert it succeeded, showing its output if not."""
    proc = _run(cmd, cwd, timeout, env)
    assert proc.returncode == 0, _shown(cmd, proc)
    return proc


def run_failing(cmd: list[str], cwd: Path, timeout: int = 600, env: dict | None = None) -> subprocess.CompletedProcess:
    """Run a command that must fail: assert a non-zero exit code, showing its output if it succeeded."""
    proc = _run(cmd, cwd, timeout, env)
    assert proc.returncode != 0, _shown(cmd, proc)
    return proc


#: The environment under which Python lists every module it imports on stderr (``-X importtime``).
IMPORT_TIMES = {"PYTHONPROFILEIMPORTTIME": "1"}


def imported_modules(stderr: str) -> set[str]:
    """The modules a process run with `IMPORT_TIMES` imported, read from its stderr."""
    lines = (line.split("|")[-1].strip() for line in stderr.splitlines() if line.startswith("import time:"))
    return {name for name in lines if name and " " not in name}  # not the header line


def error_line(proc: subprocess.CompletedProcess | str, prefix: str = "error: ") -> str:
    """The one line of stderr (a finished process's, or the text) that reports the error; asserts there is exactly
    one, that it starts with ``prefix`` and that no traceback was printed."""
    stderr = proc if isinstance(proc, str) else proc.stderr
    assert "Traceback" not in stderr, stderr
    lines = [line for line in stderr.splitlines() if "error:" in line]
    assert len(lines) == 1, stderr
    assert lines[0].startswith(prefix), lines[0]
    return lines[0]
