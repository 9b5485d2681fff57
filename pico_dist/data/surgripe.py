"""Reader for the SurgRIPE layout exactly as the organisers ship it (DESIGN §1).

```
<root>/<TOOL>/<SPLIT>/image/<i>.png  mask/<i>.png  pose/<i>.npy  config.yaml  joint.npy  [depth/<i>.npy]
```
Images, masks and poses pair by natural sort of their listings. Poses are (3,4) [R|t], t in mm,
``x_cam = R x_model + t``. K is ``cam.camera_matrix.data`` (row-major) of config.yaml: plain YAML, or
OpenCV ``%YAML:1.0`` with ``!!opencv-matrix`` nodes (read by ``cv2.FileStorage``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import cv2
import numpy as np
import yaml
from natsort import natsorted

from pico_dist.constants import OFFICIAL_DIAMETER_MM
from pico_dist.data.model_symmetry import model_symmetry_group
from pico_dist.geometry.so3 import ROTATION_ATOL, rotation_problems

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


class DataError(ValueError):
    """A data file is missing or malformed; the message names the file and what is wrong."""


@dataclass(frozen=True)
class Sample:
    """One frame: rgb (H,W,3) uint8, mask (H,W) bool, pose (3,4) float64 [R|t] mm, K (3,3) px."""

    rgb: np.ndarray
    mask: np.ndarray
    pose: np.ndarray
    K: np.ndarray
    name: str
    depth_mm: np.ndarray | None = None


@dataclass(frozen=True)
class FrameFiles:
    """The files of one frame; ``depth`` is the synthetic extra (exact depth), None when absent."""

    name: str
    image: Path | None
    mask: Path | None
    pose: Path | None
    depth: Path | None


def _stems(folder: Path, suffixes: tuple[str, ...]) -> dict[str, Path]:
    if not folder.is_dir():
        return {}
    files = [p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in suffixes]
    return {p.stem: p for p in natsorted(files, key=lambda p: p.name)}


FRAME_KINDS = ("image", "mask", "pose")
_DEFAULT_SUFFIX = {"image": ".png", "mask": ".png", "pose": ".npy"}


def list_frames(split_dir: Path) -> list[FrameFiles]:
    """All frame names found under image/, mask/ or pose/, natural-sorted, with their files (None if absent)."""
    images = _stems(split_dir / "image", IMAGE_SUFFIXES)
    masks = _stems(split_dir / "mask", IMAGE_SUFFIXES)
    poses = _stems(split_dir / "pose", (".npy",))
    depths = _stems(split_dir / "depth", (".npy",))
    names = natsorted(set(images) | set(masks) | set(poses))
    return [FrameFiles(n, images.get(n), masks.get(n), poses.get(n), depths.get(n)) for n in names]


def frame_suffixes(frames: Sequence[FrameFiles]) -> dict[str, str]:
    """The file suffix of each of image/, mask/, pose/ in a split: pose ``.npy``; image and mask the most common
    suffix among their files, else the other image folder's, else ``.png``."""
    found: dict[str, str] = {}
    for kind in ("image", "mask"):
        suffixes = [p.suffix for p in (getattr(f, kind) for f in frames) if p is not None]
        if suffixes:
            found[kind] = max(sorted(set(suffixes)), key=suffixes.count)
    image = found.get("image", found.get("mask", _DEFAULT_SUFFIX["image"]))
    mask = found.get("mask", found.get("image", _DEFAULT_SUFFIX["mask"]))
    return {"image": image, "mask": mask, "pose": _DEFAULT_SUFFIX["pose"]}


def missing_files(split_dir: Path, frame: FrameFiles, suffixes: dict[str, str]) -> list[tuple[str, Path]]:
    """(kind, path it would have) for each of the frame's image/mask/pose files that is absent."""
    return [
        (kind, split_dir / kind / f"{frame.name}{suffixes[kind]}")
        for kind in FRAME_KINDS
        if getattr(frame, kind) is None
    ]


class _OpenCVYAMLLoader(yaml.SafeLoader):
    """PyYAML's safe loader that reads an ``!!opencv-matrix`` node as the mapping it is (rows, cols, dt, data)."""


_OpenCVYAMLLoader.add_constructor(
    "tag:yaml.org,2002:opencv-matrix", lambda loader, node: loader.construct_mapping(node, deep=True)
)


def _numbers(node: cv2.FileNode) -> list[float] | None:
    """The numbers of a FileStorage sequence node, or None when it is not a sequence of numbers."""
    if not node.isSeq():
        return None
    items = [node.at(i) for i in range(node.size())]
    if not all(item.isReal() or item.isInt() for item in items):
        return None
    return [item.real() for item in items]


def _matrix_values(node: cv2.FileNode) -> list[float] | None:
    """Values of an ``!!opencv-matrix`` node (``.mat()``), a ``{data: [...]}`` map or a sequence; None if absent."""
    if node.isNone():
        return None
    if node.isMap() and not node.getNode("dt").isNone():
        mat = node.mat()
        return None if mat is None else mat.reshape(-1).astype(np.float64).tolist()
    if node.isMap():
        return _numbers(node.getNode("data"))
    return _numbers(node)


def _read_opencv_storage(path: Path) -> dict:
    """An OpenCV ``%YAML`` file through ``cv2.FileStorage`` -> the same nested dict that yaml.safe_load gives.

    Raises ``cv2.error`` (or SystemError wrapping it) when OpenCV's parser rejects the file.
    """
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        if not fs.isOpened():
            raise cv2.error(f"cv2.FileStorage cannot open {path}")
        cam, dataset = fs.getNode("cam"), fs.getNode("dataset")
        cfg: dict = {}
        if cam.isMap():
            K = _matrix_values(cam.getNode("camera_matrix"))
            cfg["cam"] = {"camera_matrix": None if K is None else {"data": K}}
            cfg["cam"]["dist_coeff"] = _matrix_values(cam.getNode("dist_coeff"))
        if dataset.isMap() and dataset.getNode("3d_model").isString():
            cfg["dataset"] = {"3d_model": dataset.getNode("3d_model").string()}
        return cfg
    finally:
        fs.release()


def _load_config_mapping(path: Path) -> dict:
    """config.yaml -> nested dict. Plain YAML: yaml.safe_load. ``%YAML`` (OpenCV): cv2.FileStorage; a file OpenCV's
    parser rejects (e.g. a key starting with a digit, such as ``3d_model``) is read by PyYAML without its OpenCV
    directive line, ``!!opencv-matrix`` nodes as mappings."""
    text = path.read_text()
    if not text.startswith("%YAML"):
        try:
            return yaml.safe_load(text)
        except yaml.YAMLError as e:
            raise DataError(f"{path}: not valid YAML ({_yaml_error_summary(e)})") from e
    try:
        return _read_opencv_storage(path)
    except (cv2.error, SystemError) as cv_error:
        body = text.partition("\n")[2]  # OpenCV's "%YAML:1.0" is not a directive PyYAML accepts
        try:
            return yaml.load(body, Loader=_OpenCVYAMLLoader)  # a SafeLoader subclass: safe
        except yaml.YAMLError as e:
            opencv = _opencv_error_summary(cv_error, path)
            raise DataError(
                f"{path}: not valid YAML (cv2.FileStorage: {opencv}; PyYAML: {_yaml_error_summary(e, 1)})"
            ) from e


def _yaml_error_summary(e: yaml.YAMLError, line_offset: int = 0) -> str:
    """One line: PyYAML's problem and where (1-based line and column of the file)."""
    mark = getattr(e, "problem_mark", None)
    if isinstance(e, yaml.MarkedYAMLError) and e.problem and mark is not None:
        return f"{e.problem} at line {mark.line + 1 + line_offset}, column {mark.column + 1}"
    return _first_line(e)


def _opencv_error_summary(e: BaseException, path: Path) -> str:
    """One line from OpenCV's parser error (it is raised as SystemError wrapping cv2.error; the parse location,
    ``<path>(<line>): <problem>``, is in the error's ``func``)."""
    cause = e if isinstance(e, cv2.error) else e.__cause__
    if isinstance(cause, cv2.error) and getattr(cause, "func", ""):
        where, _, problem = str(cause.func).partition("): ")
        line = where.removeprefix(f"{path}(")
        return f"{problem} at line {line}" if problem and line.isdigit() else str(cause.func)
    return _first_line(cause or e)


def _first_line(e: BaseException) -> str:
    """The first non-empty line of an exception's message, or its type name."""
    lines = [line.strip() for line in str(e).splitlines() if line.strip()]
    return lines[0] if lines else type(e).__name__


def read_camera_config(path: Path) -> tuple[np.ndarray, np.ndarray | None, str]:
    """config.yaml -> (K (3,3) px, distortion coefficients or None, 3D model file name)."""
    if not path.is_file():
        raise DataError(f"{path}: config.yaml is missing")
    cfg = _load_config_mapping(path)
    try:
        data = cfg["cam"]["camera_matrix"]["data"]
    except (KeyError, TypeError) as e:
        raise DataError(f"{path}: missing key cam.camera_matrix.data") from e
    try:
        K = np.asarray(data, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise DataError(f"{path}: cam.camera_matrix.data must be 9 numbers, got {data!r}") from e
    if K.size != 9:
        raise DataError(f"{path}: cam.camera_matrix.data has {K.size} values, expected 9 (row-major 3x3)")
    K = K.reshape(3, 3)
    dist = (cfg.get("cam") or {}).get("dist_coeff")
    if isinstance(dist, dict):
        dist = dist.get("data")
    dist_arr = None if dist is None else np.asarray(dist, dtype=np.float64).reshape(-1)
    model = ((cfg.get("dataset") or {}).get("3d_model")) or "joint.npy"
    return K, dist_arr, str(model)


def check_K(K: np.ndarray, image_size: tuple[int, int] | None = None) -> list[str]:
    """Problems with intrinsics K (3,3): positive focal lengths, zero skew row, last row [0,0,1], centre in image."""
    problems = []
    if not np.all(np.isfinite(K)):
        return ["K has non-finite values"]
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        problems.append(f"K focal lengths must be positive, got fx={K[0, 0]} fy={K[1, 1]}")
    if not np.allclose(K[2], [0, 0, 1]) or abs(K[1, 0]) > 1e-9:
        problems.append(f"K is not an upper-triangular camera matrix with last row [0,0,1]: {K.tolist()}")
    if image_size is not None:
        W, H = image_size
        if not (0 <= K[0, 2] <= W and 0 <= K[1, 2] <= H):
            problems.append(f"K principal point ({K[0, 2]:.1f}, {K[1, 2]:.1f}) lies outside the {W}x{H} image")
    return problems


def check_pose(pose: np.ndarray, atol: float = ROTATION_ATOL) -> list[str]:
    """Problems with a pose: shape (3,4), finite, R in SO(3), z > 0.

    R is checked by `pico_dist.geometry.so3.rotation_problems`: ``max|RᵀR − I| < atol`` and ``det R > 0``.
    """
    if pose.shape != (3, 4):
        return [f"pose has shape {pose.shape}, expected (3, 4) [R|t]"]
    if not np.all(np.isfinite(pose)):
        return ["pose has non-finite values"]
    problems = rotation_problems(pose[:, :3], atol)
    if pose[2, 3] <= 0:
        problems.append(f"translation z = {pose[2, 3]:.3f} mm is not in front of the camera")
    return problems


def read_pose(path: Path) -> np.ndarray:
    """pose/<i>.npy -> (3,4) float64, validated; raises DataError naming the file."""
    try:
        pose = np.load(path, allow_pickle=False).astype(np.float64)
    except Exception as e:  # noqa: BLE001 - any unreadable file is a data error
        raise DataError(f"{path}: cannot read pose ({e})") from e
    problems = check_pose(pose)
    if problems:
        raise DataError(f"{path}: " + "; ".join(problems))
    return pose


def read_rgb(path: Path) -> np.ndarray:
    """image/<i>.png -> (H,W,3) uint8 RGB."""
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise DataError(f"{path}: image cannot be decoded")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def read_mask(path: Path) -> np.ndarray:
    """mask/<i>.png -> (H,W) bool (any non-zero channel)."""
    m = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if m is None:
        raise DataError(f"{path}: mask cannot be decoded")
    if m.ndim == 3:
        m = m.max(axis=2)
    return m > 0


def read_model_points(path: Path) -> np.ndarray:
    """joint.npy -> (N,3) float64 model points, mm."""
    if not path.is_file():
        raise DataError(f"{path}: 3D model (joint.npy) is missing")
    pts = np.load(path, allow_pickle=False).astype(np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0 or not np.all(np.isfinite(pts)):
        raise DataError(f"{path}: expected finite (N,3) model points, got shape {pts.shape}")
    return pts


def bbox_diagonal_mm(points: np.ndarray) -> float:
    """Diagonal of the axis-aligned bounding box of points (N,3), mm (the official 'diameter')."""
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))


class SurgRIPESplit:
    """One tool/split of a SurgRIPE-layout root: ``len``, ``split[i] -> Sample``, model points and diameter."""

    def __init__(self, root: str | Path, tool: str, split: str, load_depth: bool = False):
        self.root = Path(root)
        self.tool, self.split = tool, split
        self.dir = self.root / tool / split
        if not self.root.is_dir():
            what = "is a file, not a data folder" if self.root.exists() else "data folder does not exist"
            raise DataError(f"{self.root}: {what} (expected <root>/{tool}/{split}/image/0.png ...)")
        if not self.dir.is_dir():
            found = sorted(p.name for p in self.dir.parent.iterdir() if p.is_dir()) if self.dir.parent.is_dir() else []
            raise DataError(f"{self.dir}: split folder does not exist (found: {', '.join(found) or 'nothing'})")
        self.K, self.dist_coeff, self.model_file = read_camera_config(self.dir / "config.yaml")
        self.load_depth = load_depth
        self.frames = list_frames(self.dir)
        suffixes = frame_suffixes(self.frames)
        for f in self.frames:
            missing = missing_files(self.dir, f, suffixes)
            if missing:
                raise DataError("; ".join(f"{path}: {kind} file is missing" for kind, path in missing))
        if not self.frames:
            raise DataError(f"{self.dir}: no frames found under image/")

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def names(self) -> list[str]:
        return [f.name for f in self.frames]

    @cached_property
    def model_points(self) -> np.ndarray:
        """(N,3) model points of the joint, mm."""
        return read_model_points(self.dir / self.model_file)

    @cached_property
    def symmetries(self) -> np.ndarray:
        """(G,3,3) symmetry group of joint.npy (the identity alone for an asymmetric model), for the
        symmetry-aware rotation error; computed once per model and cached on disk."""
        return model_symmetry_group(self.model_points)

    @cached_property
    def diameter_mm(self) -> float:
        """Official diameter for LND/MBF, else the bbox diagonal of joint.npy."""
        return OFFICIAL_DIAMETER_MM.get(self.tool) or bbox_diagonal_mm(self.model_points)

    def pose(self, i: int) -> np.ndarray:
        """(3,4) ground-truth pose of frame i without decoding the images."""
        return read_pose(self.frames[i].pose)

    def __getitem__(self, i: int) -> Sample:
        if not -len(self) <= i < len(self):
            raise IndexError(i)
        f = self.frames[i]
        rgb, mask = read_rgb(f.image), read_mask(f.mask)
        if mask.shape != rgb.shape[:2]:
            raise DataError(f"{f.mask}: mask size {mask.shape[::-1]} differs from image size {rgb.shape[1::-1]}")
        depth = None
        if self.load_depth:
            if f.depth is None:
                raise DataError(f"{self.dir / 'depth'}: no depth file for frame {f.name!r}")
            depth = np.load(f.depth, allow_pickle=False).astype(np.float32)
        return Sample(rgb=rgb, mask=mask, pose=read_pose(f.pose), K=self.K, name=f.name, depth_mm=depth)

    def __repr__(self) -> str:
        return f"SurgRIPESplit({str(self.root)!r}, {self.tool!r}, {self.split!r}, frames={len(self)})"
