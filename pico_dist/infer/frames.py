"""Frames for `pico-dist infer`: the images of a folder (natural sort, as SurgRIPE pairs them) or a video's frames.

A frame that cannot be read is a `Frame` with ``error`` set (the caller reports it by name and goes on), never an
exception; a missing folder, a folder without images or a video that cannot be opened is one clear error. Given the
`Camera` whose K decodes the poses (``--camera``'s config.yaml), a frame whose size differs from the one K was
calibrated for is a `DataError` naming the image (or the video and frame), its size and the calibrated size: every
pose of it would be wrong. A config.yaml that states no size (``cam.image_width``/``cam.image_height``; the
organisers' files do not) skips the check, and so does ``camera=None``.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from natsort import natsorted

from pico_dist.data.surgripe import Camera, DataError, image_size_problem

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")

#: OpenCV >= 4.10 decodes straight to RGB (no BGR -> RGB copy of every frame afterwards).
_IMREAD_RGB = getattr(cv2, "IMREAD_COLOR_RGB", None)


@dataclass(frozen=True)
class Frame:
    """``name`` (the image's stem, or the video frame's index), ``rgb`` (H,W,3) uint8 or None with ``error``."""

    name: str
    rgb: np.ndarray | None
    error: str | None = None

    def pixels(self) -> np.ndarray:
        """``rgb``; for a frame that could not be read, a `DataError` with its ``error``."""
        if self.rgb is None:
            raise DataError(self.error or f"{self.name}: unreadable")
        return self.rgb


def image_files(folder: str | Path) -> list[Path]:
    """The image files of ``folder`` (by suffix), naturally sorted (``2.png`` before ``10.png``)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: image folder does not exist")
    files = natsorted((p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES), key=lambda p: p.name)
    if not files:
        raise FileNotFoundError(f"{folder}: no images ({', '.join(IMAGE_SUFFIXES)}) in the folder")
    return files


def check_frame_size(where: Path | str, rgb: np.ndarray, camera: Camera | None) -> None:
    """DataError ``<where>: image size WxH differs from the wxh K was calibrated for (<config.yaml>)`` when the frame
    rgb (H,W,3) is not of the size K of ``camera`` was calibrated for; nothing when it is or no size is known."""
    problem = None if camera is None else image_size_problem(where, (rgb.shape[1], rgb.shape[0]), camera)
    if problem:
        raise DataError(problem)


def read_frame(path: Path, camera: Camera | None = None) -> Frame:
    """One image file -> a Frame (RGB), or a Frame with the reason it cannot be read; DataError when its size is not
    the one ``camera``'s K was calibrated for (`check_frame_size`)."""
    try:
        img = cv2.imread(str(path), cv2.IMREAD_COLOR if _IMREAD_RGB is None else _IMREAD_RGB)
    except cv2.error as e:  # pragma: no cover - OpenCV returns None for most bad files
        img, why = None, str(e).splitlines()[0]
    else:
        why = "cannot be decoded as an image"
    if img is None:
        return Frame(path.stem, None, f"{path}: {why}")
    check_frame_size(path, img, camera)
    return Frame(path.stem, img if _IMREAD_RGB is not None else cv2.cvtColor(img, cv2.COLOR_BGR2RGB))


def image_frames(
    files: list[Path], prefetch: int = 8, workers: int = 2, camera: Camera | None = None
) -> Iterator[Frame]:
    """Frames of ``files`` in order, decoded by ``workers`` threads up to ``prefetch`` frames ahead of the consumer
    (PNG decoding releases the GIL, so it overlaps the networks); each checked against ``camera`` (`read_frame`)."""
    with ThreadPoolExecutor(workers) as pool:
        pending = deque(pool.submit(read_frame, f, camera) for f in files[:prefetch])
        for i in range(len(files)):
            frame = pending.popleft().result()  # popped: the frame is released once consumed
            if i + prefetch < len(files):
                pending.append(pool.submit(read_frame, files[i + prefetch], camera))
            yield frame


def open_video(path: str | Path) -> tuple[cv2.VideoCapture, float, int]:
    """(capture, frames per second (25 when unknown), frame count (0 when unknown)) of a video file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: video file does not exist")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise ValueError(f"{path}: cannot be opened as a video")
    fps = cap.get(cv2.CAP_PROP_FPS) or 25.0
    return cap, float(fps), int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)


def video_frames(cap: cv2.VideoCapture, camera: Camera | None = None, video: Path | str = "video") -> Iterator[Frame]:
    """The frames of an open video, named by index (0, 1, ...); each checked against ``camera`` (`check_frame_size`,
    naming ``<video> frame <i>``); the capture is released at the end, or when a frame is refused."""
    try:
        i = 0
        while True:
            ok, bgr = cap.read()
            if not ok:
                break
            check_frame_size(f"{video} frame {i}", bgr, camera)
            yield Frame(str(i), cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
            i += 1
    finally:
        cap.release()
