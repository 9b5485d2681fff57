"""Reader for the SurgRIPE layout exactly as the organisers ship it (docs/design/data.md).

```
<root>/<TOOL>/<SPLIT>/image/<i>.png  mask/<i>.png  pose/<i>.npy  config.yaml  joint.npy  [depth/<i>.npy]
```
Images, masks and poses pair by natural sort of their listings. Poses are (3,4) [R|t], t in mm,
``x_cam = R x_model + t``. K is ``cam.camera_matrix.data`` (row-major) of config.yaml: plain YAML, or
OpenCV ``%YAML:1.0`` with ``!!opencv-matrix`` nodes (read by ``cv2.FileStorage``), validated against the schema
of `pico_dist.data.camera_config`.

Every problem is a `DataError` of one line naming the file (and the key, where there is one) and what is wrong:
a config.yaml that is not UTF-8, not YAML or of the wrong shape; a K with a zero, negative or non-finite focal length;
a ``.npy`` file that is no ``.npy`` file or holds no numbers; a pose that is no rotation, behind the camera or whose
translation is not in millimetres (`MIN_TRANSLATION_MM`, `MAX_TRANSLATION_MM`); an image whose size differs from the
one K was calibrated for (only when config.yaml states it: ``cam.image_width``/``cam.image_height``; the organisers'
files do not, and the check is then skipped).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from natsort import natsorted
from pydantic import ValidationError

from pico_dist.constants import OFFICIAL_DIAMETER_MM
from pico_dist.data.camera_config import Camera, parse_camera, schema_problems
from pico_dist.data.camera_config import check_K as check_K  # re-exported: check-data's principal-point check
from pico_dist.data.model_symmetry import model_symmetry_group
from pico_dist.geometry.so3 import ROTATION_ATOL, rotation_problems

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")

#: Plausible norm of a pose's translation, mm. An endoscope sees the instrument at a few centimetres (SurgRIPE's
#: wrist at about 50-150 mm, docs/design/data.md); nothing closer than 5 mm to the lens is in focus and nothing
#: beyond 1 m is inside a patient. A pose written in metres has a norm of about 0.05-0.2 (below the lower bound), one in
#: micrometres 5e4 or more (above the upper bound).
MIN_TRANSLATION_MM = 5.0
MAX_TRANSLATION_MM = 1000.0

#: The first bytes of every NumPy ``.npy`` file.
NPY_MAGIC = b"\x93NUMPY"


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


@dataclass(frozen=True)
class PairedFrame(FrameFiles):
    """A frame of a loaded split (`SurgRIPESplit.frames`): its image, mask and pose files all present."""

    image: Path
    mask: Path
    pose: Path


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


def _opencv_matrix(loader: _OpenCVYAMLLoader, node: yaml.MappingNode) -> dict[Any, Any]:
    return loader.construct_mapping(node, deep=True)  # another kind of node: PyYAML's ConstructorError


_OpenCVYAMLLoader.add_constructor("tag:yaml.org,2002:opencv-matrix", _opencv_matrix)


#: Scalars that YAML reads as null but cv2.FileStorage as strings.
_YAML_NULLS = ("~", "null", "Null", "NULL")


def _node_value(node: cv2.FileNode) -> object:
    """A cv2.FileStorage node -> the value yaml.safe_load gives (mapping, list, number, string or None); an
    ``!!opencv-matrix`` node -> ``{rows, cols, data}`` with its values row-major."""
    if node.isMap():
        mat = node.mat() if not node.getNode("dt").isNone() else None
        if mat is not None:
            rows, cols = (mat.shape[0], mat.shape[1] if mat.ndim > 1 else 1)
            return {"rows": rows, "cols": cols, "data": mat.reshape(-1).astype(np.float64).tolist()}
        return {key: _node_value(node.getNode(key)) for key in node.keys()}
    if node.isSeq():
        return [_node_value(node.at(i)) for i in range(node.size())]
    if node.isInt():
        return int(node.real())
    if node.isReal():
        return node.real()
    if node.isString():
        text = node.string()
        return None if text in _YAML_NULLS else text
    return None


def _read_opencv_storage(path: Path) -> object:
    """An OpenCV ``%YAML`` file through ``cv2.FileStorage`` -> the same nested value that yaml.safe_load gives.

    Raises ``cv2.error`` (or SystemError wrapping it) when OpenCV's parser rejects the file.
    """
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        if not fs.isOpened():
            raise cv2.error(f"cv2.FileStorage cannot open {path}")
        return _node_value(fs.root())
    finally:
        fs.release()


def _config_text(path: Path) -> str:
    """config.yaml's text; DataError naming the file when it is not UTF-8."""
    data = path.read_bytes()
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise DataError(
            f"{path}: not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start}): config.yaml must be YAML"
        ) from None


def _load_config_mapping(path: Path) -> object:
    """config.yaml -> nested dict (or whatever else its YAML holds, for the schema to reject). Plain YAML:
    yaml.safe_load. ``%YAML`` (OpenCV): cv2.FileStorage; a file OpenCV's parser rejects (e.g. a key starting with a
    digit, such as ``3d_model``) is read by PyYAML without its OpenCV directive line, ``!!opencv-matrix`` nodes as
    mappings."""
    text = _config_text(path)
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
    func = getattr(cause, "func", None) if isinstance(cause, cv2.error) else None
    if func:
        where, _, problem = str(func).partition("): ")
        line = where.removeprefix(f"{path}(")
        return f"{problem} at line {line}" if problem and line.isdigit() else str(func)
    return _first_line(cause or e)


def _first_line(e: BaseException) -> str:
    """The first non-empty line of an exception's message, or its type name."""
    lines = [line.strip() for line in str(e).splitlines() if line.strip()]
    return lines[0] if lines else type(e).__name__


def read_camera(path: Path) -> Camera:
    """config.yaml -> `Camera` (K (3,3) px, distortion or None, 3D model file name, calibrated frame size (W, H) px
    or None), validated by the schema of `pico_dist.data.camera_config`; a DataError
    ``<path>: <dotted key>: <what is wrong>`` (every problem, ``; ``-joined) otherwise."""
    if not path.is_file():
        raise DataError(f"{path}: config.yaml is missing")
    cfg = _load_config_mapping(path)
    if cfg is None:
        raise DataError(f"{path}: config.yaml is empty (expected cam.camera_matrix.data, 9 numbers)")
    try:
        return parse_camera(cfg, path)
    except ValidationError as e:
        raise DataError(f"{path}: " + "; ".join(schema_problems(e))) from None


def read_camera_config(path: Path) -> tuple[np.ndarray, np.ndarray | None, str]:
    """config.yaml -> (K (3,3) px, distortion coefficients or None, 3D model file name); see `read_camera`."""
    camera = read_camera(path)
    return camera.K, camera.dist_coeff, camera.model_file


def image_size_problem(image: Path | str, size: tuple[int, int], camera: Camera) -> str | None:
    """``<image>: image size WxH differs from ...`` when ``size`` (W, H) px is not the size the camera's K was
    calibrated for; None when it is, or when its config.yaml states no size (the check is then skipped)."""
    if camera.image_size is None or tuple(size) == camera.image_size:
        return None
    (W, H), (w, h) = size, camera.image_size
    return f"{image}: image size {W}x{H} differs from the {w}x{h} K was calibrated for ({camera.source})"


def check_pose(pose: np.ndarray, atol: float = ROTATION_ATOL) -> list[str]:
    """Problems with a pose: shape (3,4), finite, R in SO(3), z > 0, translation norm in mm range.

    R is checked by `pico_dist.geometry.so3.rotation_problems`: ``max|RᵀR − I| < atol`` and ``det R > 0``; the
    translation's norm must lie in [`MIN_TRANSLATION_MM`, `MAX_TRANSLATION_MM`] (a pose in metres does not).
    """
    if pose.shape != (3, 4):
        return [f"pose has shape {pose.shape}, expected (3, 4) [R|t]"]
    if not np.all(np.isfinite(pose)):
        return ["pose has non-finite values"]
    problems = rotation_problems(pose[:, :3], atol)
    if pose[2, 3] <= 0:
        problems.append(f"translation z = {pose[2, 3]:.3f} mm is not in front of the camera")
    problems.extend(translation_problems(pose[:, 3]))
    return problems


def translation_problems(t: np.ndarray) -> list[str]:
    """A problem when the norm of t (3,) mm lies outside [`MIN_TRANSLATION_MM`, `MAX_TRANSLATION_MM`]."""
    norm = float(np.linalg.norm(t))
    if MIN_TRANSLATION_MM <= norm <= MAX_TRANSLATION_MM:
        return []
    hint = "is the pose in metres?" if norm < MIN_TRANSLATION_MM else "is the pose in micrometres, or not [R|t]?"
    return [
        f"translation norm {norm:.3g} mm is outside [{MIN_TRANSLATION_MM:g}, {MAX_TRANSLATION_MM:g}] mm: {hint} "
        "SurgRIPE poses are in mm"
    ]


def load_npy(path: Path, what: str) -> np.ndarray:
    """A ``.npy`` file of numbers (integer or float) -> the array as stored; a DataError naming the file when it
    cannot be read, is not a ``.npy`` file (e.g. text) or holds strings, booleans or objects. ``what``: what the file
    should hold, for the message."""
    try:
        f = path.open("rb")  # opened once: this runs for every pose a training step reads
    except OSError as e:
        raise DataError(f"{path}: cannot read {what} ({e.strerror or e})") from None
    with f:
        head = f.read(len(NPY_MAGIC))
        if head != NPY_MAGIC:
            raise DataError(f"{path}: not a NumPy .npy file ({what} expected; it starts with {head!r})")
        f.seek(0)
        try:
            arr = np.load(f, allow_pickle=False)
        except (ValueError, OSError, EOFError) as e:
            raise DataError(f"{path}: cannot read {what} ({_first_line(e)})") from None
    if arr.dtype.kind not in "iuf":
        raise DataError(f"{path}: {what} holds {_dtype_kind(arr.dtype)} (dtype {arr.dtype}), expected numbers")
    return arr


def _dtype_kind(dtype: np.dtype) -> str:
    """What a non-numeric dtype holds, in words."""
    kinds = {"U": "strings", "S": "bytes", "b": "booleans", "O": "objects", "c": "complex numbers", "V": "records"}
    return kinds.get(dtype.kind, f"{dtype.kind!r} values")


def read_pose(path: Path) -> np.ndarray:
    """pose/<i>.npy -> (3,4) float64 [R|t], t in mm, validated (`check_pose`); raises DataError naming the file."""
    pose = load_npy(path, "pose").astype(np.float64)
    problems = check_pose(pose)
    if problems:
        raise DataError(f"{path}: " + "; ".join(problems))
    return pose


def read_depth(path: Path, image_size: tuple[int, int] | None = None) -> np.ndarray:
    """depth/<i>.npy -> (H,W) float32 mm, 0 = no depth; DataError naming the file unless it is a finite,
    non-negative (H,W) array (of the image's size (W, H) px when given)."""
    depth = load_npy(path, "depth (H,W) mm").astype(np.float32)
    if depth.ndim != 2 or depth.size == 0:
        raise DataError(f"{path}: depth has shape {depth.shape}, expected (H, W)")
    if image_size is not None and depth.shape[::-1] != tuple(image_size):
        W, H = image_size
        raise DataError(f"{path}: depth size {depth.shape[1]}x{depth.shape[0]} differs from the image's {W}x{H}")
    if not np.all(np.isfinite(depth)) or depth.min() < 0:
        raise DataError(f"{path}: depth must be finite and >= 0 mm (0 = no depth)")
    return depth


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
    pts = load_npy(path, "model points (N,3) mm").astype(np.float64)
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
        self.camera = read_camera(self.dir / "config.yaml")
        self.K, self.dist_coeff, self.model_file = self.camera.K, self.camera.dist_coeff, self.camera.model_file
        self.load_depth = load_depth
        listed = list_frames(self.dir)
        suffixes = frame_suffixes(listed)
        self.frames: list[PairedFrame] = []
        for f in listed:
            if f.image is None or f.mask is None or f.pose is None:
                missing = missing_files(self.dir, f, suffixes)
                raise DataError("; ".join(f"{path}: {kind} file is missing" for kind, path in missing))
            self.frames.append(PairedFrame(f.name, f.image, f.mask, f.pose, f.depth))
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
        size = (rgb.shape[1], rgb.shape[0])
        wrong_size = image_size_problem(f.image, size, self.camera)
        if wrong_size:
            raise DataError(wrong_size)
        if mask.shape != rgb.shape[:2]:
            raise DataError(f"{f.mask}: mask size {mask.shape[::-1]} differs from image size {rgb.shape[1::-1]}")
        depth = None
        if self.load_depth:
            if f.depth is None:
                raise DataError(f"{self.dir / 'depth'}: no depth file for frame {f.name!r}")
            depth = read_depth(f.depth, size)
        return Sample(rgb=rgb, mask=mask, pose=read_pose(f.pose), K=self.K, name=f.name, depth_mm=depth)

    def __repr__(self) -> str:
        return f"SurgRIPESplit({str(self.root)!r}, {self.tool!r}, {self.split!r}, frames={len(self)})"


def require_splits(
    data_root: str | Path,
    tool: str,
    splits: list[str],
    train_split: str = "TRAIN",
    skip_missing: bool = False,
    named_by: str | None = None,
) -> tuple[SurgRIPESplit, list[SurgRIPESplit]]:
    """(the TRAIN split, each of ``splits``): what an evaluation reads (the TRAIN split for the mean-pose
    baseline), read before any model is loaded; a missing split is a DataError naming its folder and the splits
    that are there, and then ``named_by`` (where ``splits`` came from, e.g. ``eval.splits=[TEST, TEST_OCC]``)
    (``skip_missing``: left out instead)."""
    train = SurgRIPESplit(data_root, tool, train_split)
    if skip_missing:
        splits = [name for name in splits if (Path(data_root) / tool / name).is_dir()]
    if not splits and not skip_missing:
        raise ValueError("no splits to evaluate (e.g. --splits TEST TEST_OCC)")
    read = []
    for name in splits:
        try:
            read.append(SurgRIPESplit(data_root, tool, name))
        except DataError as e:
            if named_by is None:
                raise
            raise DataError(f"{e}; {named_by}") from e
    return train, read
