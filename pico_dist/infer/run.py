"""`pico-dist infer --model DIR --images DIR | --video FILE --out DIR`.

Writes the poses in the organisers' layout (``<out>/pose/<name>.npy``, 3x4 float64 [R|t] mm, ``name`` the image's
stem or the video frame's index), the frames with the pose drawn (``<out>/vis/<name>.png``, or
``<out>/<video stem>_pose.mp4``) and ``<out>/summary.json``; prints the frames per second. A frame that cannot be
read is reported by name and skipped.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np
from tqdm.auto import tqdm

from pico_dist.infer.draw import draw_pose
from pico_dist.infer.frames import Frame, image_files, image_frames, open_video, video_frames
from pico_dist.infer.runtime import Estimate, PoseRuntime


@dataclass
class InferOptions:
    batch_size: int = 8
    max_frames: int | None = None
    draw: bool = True
    progress: bool = True


@dataclass
class InferReport:
    """``frames`` estimated; ``skipped`` (name, why) unreadable; ``undetected`` names without a detection (cropped
    whole); ``pipeline_fps``: frames per second of reading, detector, crop, pose graph and decoding;
    ``overall_fps`` with writing the poses and drawings."""

    out_dir: str
    model_file: str
    frames: int = 0
    skipped: list[tuple[str, str]] = field(default_factory=list)
    undetected: list[str] = field(default_factory=list)
    pipeline_s: float = 0.0
    overall_s: float = 0.0
    video: str | None = None

    @property
    def pipeline_fps(self) -> float:
        return self.frames / self.pipeline_s if self.pipeline_s > 0 else 0.0

    @property
    def overall_fps(self) -> float:
        return self.frames / self.overall_s if self.overall_s > 0 else 0.0

    def as_dict(self) -> dict:
        return {**asdict(self), "pipeline_fps": self.pipeline_fps, "overall_fps": self.overall_fps}


Sink = Callable[[Frame, Estimate], None]


def batches(frames: Iterable[Frame], size: int, report: InferReport) -> Iterator[list[Frame]]:
    """Readable frames in batches of ``size``; unreadable ones go to ``report.skipped`` (and are printed)."""
    batch: list[Frame] = []
    for f in frames:
        if f.rgb is None:
            report.skipped.append((f.name, f.error or "unreadable"))
            tqdm.write(f"skipped {f.error}")
            continue
        batch.append(f)
        if len(batch) == size:
            yield batch
            batch = []
    if batch:
        yield batch


def run_frames(runtime: PoseRuntime, frames: Iterable[Frame], sink: Sink, report: InferReport, opts: InferOptions):
    """Estimate every readable frame in batches, hand each (frame, estimate) to ``sink``; times into ``report``."""
    start, sink_s = time.perf_counter(), 0.0
    bar = tqdm(desc="infer", unit="frame", disable=not opts.progress)
    for batch in batches(frames, opts.batch_size, report):
        estimates = runtime.estimate([f.pixels() for f in batch])
        t0 = time.perf_counter()
        for f, e in zip(batch, estimates, strict=True):
            if e.detected_box is None:
                report.undetected.append(f.name)
            sink(f, e)
        sink_s += time.perf_counter() - t0
        report.frames += len(batch)
        bar.update(len(batch))
    bar.close()
    report.overall_s = time.perf_counter() - start
    report.pipeline_s = report.overall_s - sink_s


def drawn(runtime: PoseRuntime, frame: Frame, e: Estimate) -> np.ndarray:
    """The frame (BGR) with the pose's model points and axes, the crop box and the detector's confidence."""
    label = f"{frame.name}  conf {e.confidence:.2f}" if e.detected_box is not None else f"{frame.name}  no detection"
    axis = 0.5 * runtime.spec.diameter_mm
    return draw_pose(frame.pixels(), e.P, runtime.K, runtime.model_points, axis, e.box, label)


def pose_sink(runtime: PoseRuntime, out_dir: Path, draw: bool, video: cv2.VideoWriter | None = None) -> Sink:
    """Write ``pose/<name>.npy`` and the drawing (``vis/<name>.png``, or a frame of ``video``)."""
    (out_dir / "pose").mkdir(parents=True, exist_ok=True)
    if draw and video is None:
        (out_dir / "vis").mkdir(exist_ok=True)

    def sink(frame: Frame, e: Estimate) -> None:
        np.save(out_dir / "pose" / f"{frame.name}.npy", e.P.astype(np.float64))
        if video is not None:
            video.write(drawn(runtime, frame, e))
        elif draw:
            cv2.imwrite(str(out_dir / "vis" / f"{frame.name}.png"), drawn(runtime, frame, e))

    return sink


def infer_images(runtime: PoseRuntime, folder: str | Path, out_dir: str | Path, opts: InferOptions) -> InferReport:
    files = image_files(folder)[: opts.max_frames]
    out_dir = Path(out_dir)
    report = InferReport(str(out_dir), str(runtime.pose_file))
    run_frames(
        runtime, image_frames(files, camera=runtime.camera), pose_sink(runtime, out_dir, opts.draw), report, opts
    )
    return _finish(report, out_dir)


def infer_video(runtime: PoseRuntime, path: str | Path, out_dir: str | Path, opts: InferOptions) -> InferReport:
    cap, fps, _ = open_video(path)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    W, H = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    out_video = out_dir / f"{Path(path).stem}_pose.mp4"
    writer = cv2.VideoWriter(str(out_video), cv2.VideoWriter.fourcc(*"mp4v"), fps, (W, H)) if opts.draw else None
    report = InferReport(str(out_dir), str(runtime.pose_file), video=str(out_video) if writer else None)
    frames = video_frames(cap, runtime.camera, path)
    if opts.max_frames is not None:
        frames = (f for i, f in zip(range(opts.max_frames), frames))  # noqa: B905 - stop at max_frames
    try:
        run_frames(runtime, frames, pose_sink(runtime, out_dir, opts.draw, writer), report, opts)
    finally:
        if writer is not None:
            writer.release()
    return _finish(report, out_dir)


def _finish(report: InferReport, out_dir: Path) -> InferReport:
    (out_dir / "summary.json").write_text(json.dumps(report.as_dict(), indent=2))
    return report
