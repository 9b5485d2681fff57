"""INT8: onnxruntime static quantisation of the pose graph, calibrated on TRAIN crops, and its accuracy change.

QDQ format, per-channel int8 weights, uint8 activations (onnxruntime's recommendation for x86 CPUs; VNNI/AMX run
it natively), MinMax calibration over the crops of ``calibration_frames`` TRAIN frames (the ground-truth mask box,
no augmentation), after onnxruntime's pre-processing (shape inference, graph optimisation). The accuracy change is
the INT8 graph's official metrics minus the fp32 graph's on TEST (same crops); `INT8_BOUND` is what the export
accepts without a warning (docs/realtime.md, "`pico-dist export`").
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static
from onnxruntime.quantization.shape_inference import quant_pre_process

from pico_dist.data.dataset import PICODataset
from pico_dist.data.surgripe import SurgRIPESplit
from pico_dist.export.parity import pose_difference, predict_poses_onnx
from pico_dist.metrics import add_distance_mm, add_pass, cmd_pass, rot_error_deg, trans_error_mm

#: The accepted INT8 change on TEST, INT8 minus fp32 (a warning beyond it): mean rotation error at most +1°, mean
#: translation error at most +0.5 mm, ADD(10%) at most 0.02 lower (two frames in a hundred).
INT8_BOUND: dict[str, float] = {"rot_error_deg": 1.0, "trans_error_mm": 0.5, "add_10": -0.02}

#: The official metrics whose change is reported (and logged as ``export/int8_delta/<name>``). Not ADD-S: its
#: nearest-neighbour search over joint.npy, per frame and per graph, would dominate the export's time.
DELTA_METRICS = ("rot_error_deg", "trans_error_mm", "add_10", "add_mean_mm", "cmd5")


def accuracy(P_pred: np.ndarray, P_gt: np.ndarray, model_points: np.ndarray, diameter_mm: float) -> dict[str, float]:
    """The `DELTA_METRICS` (means over frames; fractions 0..1) of P_pred against P_gt (N,3,4) mm, with the official
    metric functions."""
    R_p, t_p, R_g, t_g = P_pred[:, :, :3], P_pred[:, :, 3], P_gt[:, :, :3], P_gt[:, :, 3]
    rot, trans = rot_error_deg(R_p, R_g), trans_error_mm(t_p, t_g)
    add = add_distance_mm(R_p, t_p, R_g, t_g, model_points)
    return {
        "rot_error_deg": float(rot.mean()),
        "trans_error_mm": float(trans.mean()),
        "add_10": float(add_pass(add, diameter_mm).mean()),
        "add_mean_mm": float(add.mean()),
        "cmd5": float(cmd_pass(trans, rot).mean()),
    }


def calibration_crops(dataset: PICODataset, frames: int) -> np.ndarray:
    """Crops (M,3,S,S) float32 of ``frames`` frames of ``dataset`` spread evenly over it (all when fewer)."""
    idx = np.unique(np.linspace(0, len(dataset) - 1, min(frames, len(dataset))).round().astype(int))
    return np.stack([dataset[int(i)]["image"].numpy() for i in idx]).astype(np.float32)


class CropReader(CalibrationDataReader):
    """onnxruntime's CalibrationDataReader over crops (M,3,S,S), ``batch`` at a time."""

    def __init__(self, crops: np.ndarray, input_name: str = "image", batch: int = 8):
        self._batches: Iterator[dict[str, np.ndarray]] = iter(
            [{input_name: crops[i : i + batch]} for i in range(0, len(crops), batch)]
        )

    def get_next(self) -> dict[str, np.ndarray] | None:
        return next(self._batches, None)


def quantize_pose(fp32_path: str | Path, int8_path: str | Path, crops: np.ndarray, input_name: str = "image") -> Path:
    """Static QDQ per-channel INT8 copy of the fp32 graph, calibrated on ``crops``; one self-contained file."""
    reader = CropReader(crops, input_name)
    with tempfile.TemporaryDirectory() as tmp:
        pre = Path(tmp) / "pre.onnx"
        quant_pre_process(str(fp32_path), str(pre), skip_symbolic_shape=True)
        quantize_static(
            str(pre),
            str(int8_path),
            reader,
            quant_format=QuantFormat.QDQ,
            per_channel=True,
            activation_type=QuantType.QUInt8,
            weight_type=QuantType.QInt8,
        )
    return Path(int8_path)


@dataclass
class Int8Report:
    """INT8 against fp32 on ``split``: both graphs' metrics, ``delta`` (INT8 − fp32), per-frame pose differences
    between the two, the bound and what exceeds it."""

    split: str
    frames: int
    fp32: dict[str, float]
    int8: dict[str, float]
    delta: dict[str, float]
    pose_difference: dict[str, float]
    bound: dict[str, float]
    exceeded: list[str]

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def bound_exceeded(delta: dict[str, float], bound: dict[str, float] = INT8_BOUND) -> list[str]:
    """The changes beyond the bound: errors may grow by at most the bound, accuracies (negative bound) drop by it."""
    out = []
    for k, b in bound.items():
        if (b >= 0 and delta[k] > b) or (b < 0 and delta[k] < b):
            out.append(f"{k} changed by {delta[k]:+.3f} (bound {b:+.3f})")
    return out


def int8_accuracy(
    fp32_session, int8_session, dataset: PICODataset, split: SurgRIPESplit, progress: bool = False
) -> Int8Report:
    """The official metrics of both graphs on ``dataset``'s crops against ``split``'s ground truth."""
    P_gt = np.stack([split.pose(i) for i in dataset.indices])
    P_fp32 = predict_poses_onnx(fp32_session, dataset, progress=progress)
    P_int8 = predict_poses_onnx(int8_session, dataset, progress=progress)
    m32 = accuracy(P_fp32, P_gt, split.model_points, split.diameter_mm)
    m8 = accuracy(P_int8, P_gt, split.model_points, split.diameter_mm)
    delta = {k: m8[k] - m32[k] for k in DELTA_METRICS}
    diff = pose_difference(P_fp32, P_int8).summary()
    return Int8Report(split.split, len(dataset), m32, m8, delta, diff, dict(INT8_BOUND), bound_exceeded(delta))
