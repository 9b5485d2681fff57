"""The real-time path on ONNX Runtime: detector -> crop -> pose graph -> 3x4 camera pose, batched.

`PoseRuntime(model_dir)` loads an exported folder (`pico_dist.infer.spec`). For a batch of frames it runs the
detector, takes the most confident candidate (the paper: "the detection with the highest level of confidence"),
builds the crop as training did (box + margin, squared when the model was trained so, resized to ``image_size``),
runs the pose graph and decodes its outputs with `pico_dist.geometry.pose_encoding.predicted_pose` — the same
function training and evaluation use — in float64. A frame without a detection is cropped whole (and flagged).

Frame size: the exported ``model.json`` records K but not the frame size it was calibrated for, so the model's own
camera checks no size. `PoseRuntime.use_camera` (``pico-dist infer --camera config.yaml``) replaces K by the file's and,
when the file states the size (``cam.image_width``/``cam.image_height``), `PoseRuntime.estimate` refuses frames of
another size with a `DataError` (pass the same ``camera`` to `pico_dist.infer.frames.image_frames` to have the message
name the image file); a file that states no size skips the check.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from pico_dist.data.crop import crop_rgb
from pico_dist.data.surgripe import Camera, read_camera
from pico_dist.detect.boxes import best_candidate, candidates_from_prob, expand_box, full_frame_box
from pico_dist.detect.model import detector_input
from pico_dist.geometry.pose_encoding import crop_frame, predicted_pose
from pico_dist.infer.frames import check_frame_size
from pico_dist.infer.session import ort_session, run_pose
from pico_dist.infer.spec import DetectorSpec, ModelSpec, read_spec


@dataclass(frozen=True)
class Estimate:
    """One frame's result: ``P`` (3,4) [R|t] mm (camera frame), the crop ``box`` (4,) pixel edges, the detector's
    tight box (None: nothing detected, the whole frame was cropped), its ``confidence`` and ``candidates`` count."""

    P: np.ndarray
    box: np.ndarray
    detected_box: np.ndarray | None
    confidence: float
    candidates: int


def normalise_crops(crops: np.ndarray, mean: Sequence[float], std: Sequence[float]) -> np.ndarray:
    """RGB crops (B,S,S,3) uint8 -> (B,3,S,S) float32, scaled to [0,1] and normalised per channel."""
    x = (crops.astype(np.float32) * (1.0 / 255.0) - np.asarray(mean, np.float32)) / np.asarray(std, np.float32)
    return np.ascontiguousarray(x.transpose(0, 3, 1, 2))


class PoseRuntime:
    """An exported model folder on ONNX Runtime. ``precision``: ``auto`` (INT8 when exported, else fp32), ``fp32``
    or ``int8``; ``threads``: intra-op threads per session (None: one per core); ``providers``: onnxruntime
    execution providers (default: CUDA when present, then CPU)."""

    def __init__(
        self,
        model_dir: str | Path,
        precision: str = "auto",
        threads: int | None = None,
        providers: Sequence[str] | None = None,
    ):
        self.model_dir = Path(model_dir)
        self.spec: ModelSpec = read_spec(self.model_dir)
        self.pose_file = self.model_dir / pose_file(self.spec, precision, self.model_dir)
        self.pose_session = ort_session(self.pose_file, threads, providers)
        if self.spec.detector is None:
            raise ValueError(f"{self.model_dir / 'model.json'}: no detector (export with --detector)")
        self.detector: DetectorSpec = self.spec.detector
        self.detector_session = ort_session(self.model_dir / self.detector.file, threads, providers)
        self.model_points = np.load(self.model_dir / self.spec.model_points_file)
        self.K = self.spec.K_array
        self.camera: Camera | None = None  # the config.yaml K came from (use_camera); None: the exported K

    def use_camera(self, config: str | Path) -> Camera:
        """Decode poses with the K of a SurgRIPE config.yaml (validated, `pico_dist.data.surgripe.read_camera`); frames
        must then have the size (W, H) px that K was calibrated for, when the file states one."""
        self.camera = read_camera(Path(config))
        self.K = self.camera.K
        return self.camera

    def check_frame_sizes(self, rgbs: Sequence[np.ndarray], names: Sequence[str] | None = None) -> None:
        """DataError when a frame (H,W,3) is not of the size the camera's K was calibrated for (`use_camera`); a frame
        is named by ``names`` (e.g. its image file), else by its index in the batch."""
        for i, rgb in enumerate(rgbs):
            check_frame_size(names[i] if names is not None else f"frame {i} of the batch", rgb, self.camera)

    def detect(self, rgbs: Sequence[np.ndarray]) -> list[tuple[np.ndarray, np.ndarray | None, float, int]]:
        """Per frame (RGB (H,W,3) uint8): (crop box (4,), detected tight box or None, confidence, candidates)."""
        d, s = self.detector, self.spec
        inputs = detector_input(list(rgbs), d.input_size)
        probs = self.detector_session.run(None, {self.detector_session.get_inputs()[0].name: inputs})[0][:, 0]
        out: list[tuple[np.ndarray, np.ndarray | None, float, int]] = []
        for prob, rgb in zip(probs, rgbs, strict=True):
            size = (rgb.shape[1], rgb.shape[0])
            cands = candidates_from_prob(prob, d.input_size, size, d.threshold, d.join_px)
            best = best_candidate(cands)
            if best is None:
                out.append((full_frame_box(size), None, 0.0, 0))
            else:
                out.append((expand_box(best.box, s.margin_px, s.square), best.box, best.confidence, len(cands)))
        return out

    def crops(self, rgbs: Sequence[np.ndarray], boxes: Sequence[np.ndarray]) -> np.ndarray:
        """The pose graph's input (B,3,S,S) float32 for frames and crop boxes, as the training crops."""
        S = self.spec.image_size
        rgb_crops = np.stack([crop_rgb(rgb, box, (S, S)) for rgb, box in zip(rgbs, boxes, strict=True)])
        return normalise_crops(rgb_crops, self.spec.mean, self.spec.std)

    def poses(self, crops: np.ndarray, boxes: Sequence[np.ndarray], K: np.ndarray | None = None) -> np.ndarray:
        """P (B,3,4) float64 mm: the pose graph on ``crops`` decoded for their ``boxes`` with K (3,3) (default: the
        model's camera)."""
        s = self.spec
        out = {k: v.double() for k, v in run_pose(self.pose_session, crops).items()}
        box_t = torch.from_numpy(np.stack(boxes).astype(np.float64))
        K_t = torch.from_numpy(np.asarray(self.K if K is None else K, np.float64)).expand(len(boxes), 3, 3)
        crop = crop_frame(K_t, box_t, (s.image_size, s.image_size), s.scale_invariant_z, s.allocentric)
        return predicted_pose(out, crop).numpy()

    def estimate(
        self, rgbs: Sequence[np.ndarray], K: np.ndarray | None = None, names: Sequence[str] | None = None
    ) -> list[Estimate]:
        """Detector, crop, pose graph and decoding for a batch of frames (RGB (H,W,3) uint8). With the runtime's K
        (``K`` None) every frame must have the size it was calibrated for, when known (`check_frame_sizes`, naming
        the frames by ``names``); with another ``K`` frames of any size are taken."""
        if not rgbs:
            return []
        if K is None:
            self.check_frame_sizes(rgbs, names)
        detections = self.detect(rgbs)
        boxes = [d[0] for d in detections]
        P = self.poses(self.crops(rgbs, boxes), boxes, K)
        return [Estimate(p, box, tight, conf, n) for p, (box, tight, conf, n) in zip(P, detections, strict=True)]


def pose_file(spec: ModelSpec, precision: str, model_dir: Path) -> str:
    """The pose graph's file for ``precision`` (auto: INT8 when the folder has it)."""
    if precision not in ("auto", "fp32", "int8"):
        raise ValueError(f"precision must be auto, fp32 or int8, got {precision!r}")
    if precision == "int8" and spec.pose_int8_file is None:
        raise ValueError(f"{model_dir / 'model.json'}: no INT8 graph (export with --int8)")
    if precision in ("auto", "int8") and spec.pose_int8_file is not None:
        return spec.pose_int8_file
    return spec.pose_file
