"""Bad input never passes in silence: every corruption of a small valid data set is one `DataError` line naming the
file (and the key, where there is one) and what is wrong — from the training reader (`SurgRIPESplit`), as a problem
of `pico-dist check-data` (exit 1) and, through the real commands in subprocesses, as one ``error:`` line of
`pico-dist data-summary`, never a traceback nor a ``nan``."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from helpers import BIN, OPENCV_CONFIG, run_failing, write_organisers_layout

from pico_dist.cli import main
from pico_dist.constants import official_K
from pico_dist.data.summary import summarise
from pico_dist.data.surgripe import (
    MAX_TRANSLATION_MM,
    MIN_TRANSLATION_MM,
    DataError,
    SurgRIPESplit,
    read_camera,
    translation_problems,
)
from pico_dist.infer.frames import image_frames, read_frame
from pico_dist.infer.runtime import PoseRuntime
from pico_dist.synth.poses import SURGRIPE_Z_MM, WIDE_Z_MM

PICO_DIST = str(BIN / "pico-dist")
SPLIT = Path("LND") / "TRAIN"
FRAMES = 2
K_LND = official_K("LND")
K_DATA = ", ".join(repr(float(v)) for v in K_LND.reshape(-1))


def plain_config(extra_cam: str = "", data: str = K_DATA, tail: str = "dataset:\n  3d_model: joint.npy\n") -> str:
    """A plain-YAML config.yaml with K ``data`` (9 comma-separated numbers), ``extra_cam`` lines under cam."""
    matrix = f"  camera_matrix:\n    rows: 3\n    cols: 3\n    data: [{data}]\n"
    return f"cam:\n{matrix}  dist_coeff: null\n{extra_cam}{tail}"


def opencv_config() -> str:
    """The organisers' OpenCV-style config.yaml (tests/helpers.py) with LND's K."""
    return OPENCV_CONFIG.format(fx=K_LND[0, 0], fy=K_LND[1, 1], cx=K_LND[0, 2], cy=K_LND[1, 2])


@pytest.fixture(scope="module")
def valid_root(tmp_path_factory) -> Path:
    """LND/TRAIN with 2 frames (960x540) in the organisers' layout, plus an (empty: all zero) depth/<i>.npy each."""
    root = write_organisers_layout(tmp_path_factory.mktemp("valid"), splits=("TRAIN",), n=FRAMES)
    (root / SPLIT / "depth").mkdir()
    for i in range(FRAMES):
        np.save(root / SPLIT / "depth" / f"{i}.npy", np.zeros((540, 960), np.float32))
    return root


@pytest.fixture
def copy_of(valid_root, tmp_path) -> Path:
    """A fresh copy of the valid data set, to corrupt."""
    return Path(shutil.copytree(valid_root, tmp_path / "data"))


def load_everything(root: Path) -> None:
    """What training reads: the split (config.yaml), joint.npy, and every frame with its depth."""
    split = SurgRIPESplit(root, "LND", "TRAIN", load_depth=True)
    assert split.model_points.shape[1] == 3
    for i in range(len(split)):
        split[i]


# ------------------------------------------------------------------------------------------- the corruptions


def write_text(text: str) -> Callable[[Path], None]:
    return lambda path: path.write_text(text)


def scaled_translation(factor: float) -> Callable[[Path], None]:
    def corrupt(path: Path) -> None:
        pose = np.load(path)
        pose[:, 3] *= factor
        np.save(path, pose)

    return corrupt


def as_strings(path: Path) -> None:
    np.save(path, np.load(path).astype(str))


def truncated(path: Path) -> None:
    path.write_bytes(path.read_bytes()[:200])


@dataclass(frozen=True)
class Case:
    """``file`` (relative to the split) corrupted by ``corrupt``; the message must hold ``fragment``."""

    kind: str
    file: str
    corrupt: Callable[[Path], None]
    fragment: str

    def __str__(self) -> str:
        return self.kind


CASES = [
    Case(
        "dataset not a mapping",
        "config.yaml",
        write_text(plain_config(tail="dataset: joint.npy\n")),
        "dataset: should be a mapping of keys, got 'joint.npy'",
    ),
    Case(
        "dist_coeff a word",
        "config.yaml",
        write_text(plain_config().replace("dist_coeff: null", "dist_coeff: abc")),
        "cam.dist_coeff: should be a list of numbers or a matrix {rows, cols, data}, got 'abc'",
    ),
    Case(
        "OpenCV form, dist_coeff a word",
        "config.yaml",
        write_text(opencv_config().replace("dist_coeff: null", "dist_coeff: abc")),
        "cam.dist_coeff: should be a list of numbers or a matrix {rows, cols, data}, got 'abc'",
    ),
    Case(
        "config not UTF-8",
        "config.yaml",
        lambda path: path.write_bytes(plain_config(tail="# caf\xe9\n").encode("latin-1")),
        "not UTF-8 text (byte 0xe9",
    ),
    Case(
        "K entry a string",
        "config.yaml",
        write_text(plain_config(data=K_DATA.replace(", 0.0,", ", '0.0',", 1))),
        "cam.camera_matrix.data[1]: should be a valid number, got '0.0'",
    ),
    Case(
        "zero focal length",
        "config.yaml",
        write_text(plain_config(data="0" + K_DATA[K_DATA.index(",") :])),
        "cam.camera_matrix.data: K focal lengths must be positive, got fx=0 fy=815.999",
    ),
    Case(
        "OpenCV form, negative focal length",
        "config.yaml",
        write_text(opencv_config().replace(f"{K_LND[1, 1]}", f"-{K_LND[1, 1]}")),
        "cam.camera_matrix.data: K focal lengths must be positive, got fx=818.045 fy=-815.999",
    ),
    Case(
        "NaN focal length",
        "config.yaml",
        write_text(plain_config(data=".nan" + K_DATA[K_DATA.index(",") :])),
        "cam.camera_matrix.data[0]: should be a finite number, got nan",
    ),
    Case(
        "3d_model a number",
        "config.yaml",
        write_text(plain_config(tail="dataset:\n  3d_model: 5\n")),
        "dataset.3d_model: should be a valid string, got 5",
    ),
    Case(
        "image size differs from the calibrated one",
        "image/0.png",
        lambda path: (path.parent.parent / "config.yaml").write_text(
            plain_config("  image_width: 640\n  image_height: 480\n")
        ),
        "image size 960x540 differs from the 640x480 K was calibrated for",
    ),
    Case(
        "pose in metres",
        "pose/1.npy",
        scaled_translation(1e-3),
        "mm is outside [5, 1000] mm: is the pose in metres? SurgRIPE poses are in mm",
    ),
    Case(
        "pose in micrometres",
        "pose/0.npy",
        scaled_translation(1e3),
        "mm is outside [5, 1000] mm: is the pose in micrometres, or not [R|t]? SurgRIPE poses are in mm",
    ),
    Case("pose of strings", "pose/0.npy", as_strings, "pose holds strings (dtype <U"),
    Case("pose a text file", "pose/1.npy", write_text("1 0 0 0\n0 1 0 0\n0 0 1 100\n"), "not a NumPy .npy file"),
    Case("joint.npy a text file", "joint.npy", write_text("x y z\n"), "not a NumPy .npy file (model points"),
    Case("joint.npy of strings", "joint.npy", as_strings, "model points (N,3) mm holds strings"),
    Case("depth a text file", "depth/0.npy", write_text("0 0 0\n"), "not a NumPy .npy file (depth"),
    Case("depth truncated", "depth/1.npy", truncated, "cannot read depth"),
    Case(
        "depth of another size",
        "depth/0.npy",
        lambda path: np.save(path, np.zeros((10, 20), np.float32)),
        "depth size 20x10 differs from the image's 960x540",
    ),
    Case(
        "negative depth",
        "depth/1.npy",
        lambda path: np.save(path, -np.ones((540, 960), np.float32)),
        "depth must be finite and >= 0 mm",
    ),
]


def corrupted(root: Path, case: Case) -> Path:
    """Corrupt ``case.file`` of the copy at root; the file the message must name."""
    path = root / SPLIT / case.file
    case.corrupt(path)
    return path


@pytest.mark.parametrize("case", CASES, ids=str)
def test_the_reader_names_the_file(copy_of, case: Case) -> None:
    path = corrupted(copy_of, case)
    with pytest.raises(DataError) as raised:
        load_everything(copy_of)
    message = str(raised.value)
    assert message.startswith(f"{path}: ") and case.fragment in message
    assert "\n" not in message


@pytest.mark.parametrize("case", CASES, ids=str)
def test_check_data_reports_it(copy_of, case: Case, capsys) -> None:
    path = corrupted(copy_of, case)
    assert main(["check-data", str(copy_of)]) == 1
    problems = capsys.readouterr().out.split("problem(s):")[1].strip().splitlines()
    assert any(p.strip().startswith(f"{path}: ") and case.fragment in p for p in problems), problems


def test_the_valid_set_passes(valid_root, capsys) -> None:
    load_everything(valid_root)
    assert main(["check-data", str(valid_root)]) == 0
    assert "no problems found" in capsys.readouterr().out
    assert "nan" not in summarise(valid_root, symmetry=False)  # exact depth all zero: "no overlap", not nan


def test_a_matching_calibrated_size_passes(copy_of, capsys) -> None:
    config = copy_of / SPLIT / "config.yaml"
    config.write_text(plain_config("  image_width: 960\n  image_height: 540\n"))
    assert read_camera(config).image_size == (960, 540)
    load_everything(copy_of)
    assert main(["check-data", str(copy_of)]) == 0


def test_translation_bounds() -> None:
    assert (MIN_TRANSLATION_MM, MAX_TRANSLATION_MM) == (5.0, 1000.0)
    for norm in (MIN_TRANSLATION_MM, 100.0, MAX_TRANSLATION_MM):
        assert translation_problems(np.array([0.0, 0.0, norm])) == []
    assert translation_problems(np.array([0.0, 0.0, 0.12])) == [
        "translation norm 0.12 mm is outside [5, 1000] mm: is the pose in metres? SurgRIPE poses are in mm"
    ]
    assert translation_problems(np.array([0.0, 0.0, 1000.1]))


# ------------------------------------------------------------------------------------------- the real commands


def by_kind(kind: str) -> Case:
    return next(c for c in CASES if c.kind == kind)


@pytest.mark.parametrize("kind", ["dataset not a mapping", "depth a text file", "pose in metres"])
def test_check_data_command(copy_of, kind: str) -> None:
    case = by_kind(kind)
    path = corrupted(copy_of, case)
    proc = run_failing([PICO_DIST, "check-data", str(copy_of)], copy_of)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert any(line.strip().startswith(f"{path}: ") and case.fragment in line for line in proc.stdout.splitlines())


@pytest.mark.parametrize("kind", ["zero focal length", "config not UTF-8", "pose of strings", "depth truncated"])
def test_data_summary_command(copy_of, kind: str) -> None:
    case = by_kind(kind)
    path = corrupted(copy_of, case)
    proc = run_failing([PICO_DIST, "data-summary", str(copy_of)], copy_of)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    errors = [line for line in proc.stderr.splitlines() if "error:" in line]
    assert len(errors) == 1 and errors[0].startswith(f"error: {path}: ") and case.fragment in errors[0], proc.stderr
    assert "nan" not in proc.stdout


# ------------------------------------------------------------------------------------------- infer's frames


@pytest.fixture
def camera_640x480(tmp_path):
    """A config.yaml stating that K was calibrated for 640x480 frames, and the Camera read from it."""
    config = tmp_path / "camera.yaml"
    config.write_text(plain_config("  image_width: 640\n  image_height: 480\n"))
    return read_camera(config)


def test_infer_refuses_frames_of_another_size(valid_root, camera_640x480) -> None:
    image = valid_root / SPLIT / "image" / "0.png"
    expected = f"{image}: image size 960x540 differs from the 640x480 K was calibrated for ({camera_640x480.source})"
    with pytest.raises(DataError) as raised:
        read_frame(image, camera_640x480)
    assert str(raised.value) == expected
    with pytest.raises(DataError, match="differs from the 640x480"):
        list(image_frames([image], camera=camera_640x480))
    assert read_frame(image).rgb.shape == (540, 960, 3)  # no camera: no size to check


def test_runtime_with_a_camera_file_refuses_frames_of_another_size(camera_640x480) -> None:
    runtime = PoseRuntime.__new__(PoseRuntime)  # the size check needs no ONNX session
    runtime.use_camera(camera_640x480.source)
    np.testing.assert_array_equal(runtime.K, K_LND)
    with pytest.raises(DataError, match=r"^frame 1 of the batch: image size 960x540 differs from the 640x480"):
        runtime.check_frame_sizes([np.zeros((480, 640, 3), np.uint8), np.zeros((540, 960, 3), np.uint8)])
    with pytest.raises(DataError, match=r"^7\.png: image size"):
        runtime.estimate([np.zeros((540, 960, 3), np.uint8)], names=["7.png"])


def test_generated_poses_fit_the_translation_bounds(valid_root) -> None:
    """The fixture's poses (tests/helpers.py: z 80-140 mm) and the generator's priors (z 50-190 mm, the origin inside
    the image, so |t| < 1.3 z) lie well inside the bounds; check-data passing on generated sets (test_check_data)
    checks the generator's actual poses."""
    split = SurgRIPESplit(valid_root, "LND", "TRAIN")
    norms = [np.linalg.norm(split.pose(i)[:, 3]) for i in range(len(split))]
    assert all(MIN_TRANSLATION_MM < n < MAX_TRANSLATION_MM for n in norms)
    z_min, z_max = min(SURGRIPE_Z_MM[0], WIDE_Z_MM[0]), max(SURGRIPE_Z_MM[1], WIDE_Z_MM[1])
    assert MIN_TRANSLATION_MM < z_min and 1.3 * z_max < MAX_TRANSLATION_MM
