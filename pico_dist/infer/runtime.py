"""The real-time path on ONNX Runtime: detector -> crop -> pose graph -> 3x4 camera pose, batched.

`PoseRuntime(model_dir)` loads an exported folder (`pico_dist.infer.spec`). For a batch of frames it runs the
detector, takes the most confident candidate (the paper: "the detection with the highest level of confidence"),
builds the crop as training did (box + margin, squared when the model was trained so, resized to ``image_size``),
runs the pose graph and decodes its outputs with `pico_dist.geometry.pose_encoding.predicted_pose` — the same
function training and evaluation use — in float64. A frame without a detection is cropped whole (and flagged).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from pico_dist.data.crop import crop_rgb
from pico_dist.detect.boxes import best_candidate, candidates_from_prob, expand_box, full_frame_box
from pico_dist.detect.model import detector_input
from pico_dist.geometry.pose_encoding import crop_frame, predicted_pose
from pico_dist.infer.session import ort_session, run_pose
from pico_dist.infer.spec import ModelSpec, read_spec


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
        self.detector_session = ort_session(self.model_dir / self.spec.detector.file, threads, providers)
        self.model_points = np.load(self.model_dir / self.spec.model_points_file)
        self.K = self.spec.K_array

    def detect(self, rgbs: Sequence[np.ndarray]) -> list[tuple[np.ndarray, np.ndarray | None, float, int]]:
        """Per frame (RGB (H,W,3) uint8): (crop box (4,), detected tight box or None, confidence, candidates)."""
        d, s = self.spec.detector, self.spec
        inputs = detector_input(list(rgbs), d.input_size)
        probs = self.detector_session.run(None, {self.detector_session.get_inputs()[0].name: inputs})[0][:, 0]
        out = []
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

    def estimate(self, rgbs: Sequence[np.ndarray], K: np.ndarray | None = None) -> list[Estimate]:
        """Detector, crop, pose graph and decoding for a batch of frames (RGB (H,W,3) uint8, any sizes)."""
        if not rgbs:
            return []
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
