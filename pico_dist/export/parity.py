"""Parity of the exported pose graph with PyTorch on real frames: the raw outputs and the final poses.

Both paths decode with the same `predicted_pose` (the ONNX outputs' SVD beside the graph), so the pose difference
measures the graph alone. Tolerances (`PARITY_TOLERANCE`; docs/realtime.md,
"`pico-dist export`"): orders of magnitude above fp32 rounding, so that an export fails on a graph that computes
something else, not on rounding; each export's ``parity.json`` records the differences it found.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader
from tqdm.auto import tqdm

from pico_dist.data.dataset import PICODataset
from pico_dist.geometry.pose_encoding import predicted_pose
from pico_dist.geometry.rotations import geodesic_angle
from pico_dist.infer.session import run_pose
from pico_dist.models import PICO

#: fp32 ONNX Runtime vs PyTorch: max |Δ| of rot_raw / R and xy (their own units: tanh values, crop fractions), max
#: |Δz| / z, and the final poses' max rotation difference (degrees) and translation difference (mm).
PARITY_TOLERANCE: dict[str, float] = {
    "rotation_values": 1e-4,
    "xy": 1e-4,
    "z_relative": 1e-5,
    "pose_rotation_deg": 0.01,
    "pose_translation_mm": 0.01,
}


@dataclass
class PoseDifference:
    """Per frame, between two pose sets (N,3,4): rotation difference in degrees and translation difference in mm."""

    rotation_deg: np.ndarray
    translation_mm: np.ndarray

    def summary(self) -> dict[str, float]:
        r, t = self.rotation_deg, self.translation_mm
        return {
            "rotation_deg_median": float(np.median(r)),
            "rotation_deg_max": float(r.max()),
            "translation_mm_median": float(np.median(t)),
            "translation_mm_max": float(t.max()),
        }


def pose_difference(P_a: np.ndarray, P_b: np.ndarray) -> PoseDifference:
    """Poses P_a, P_b (N,3,4) [R|t] mm -> their per-frame rotation (deg) and translation (mm) differences."""
    a, b = torch.from_numpy(np.asarray(P_a, np.float64)), torch.from_numpy(np.asarray(P_b, np.float64))
    rot = torch.rad2deg(geodesic_angle(a[:, :, :3], b[:, :, :3], eps=0.0)).numpy()
    return PoseDifference(rot, torch.linalg.norm(a[:, :, 3] - b[:, :, 3], dim=-1).numpy())


@dataclass
class ParityReport:
    frames: int
    max_abs: dict[str, float]
    poses: dict[str, float]
    tolerance: dict[str, float] = field(default_factory=lambda: dict(PARITY_TOLERANCE))

    @property
    def failures(self) -> list[str]:
        """What exceeds its tolerance, e.g. ``["pose_rotation_deg 0.2 > 0.01"]``; empty when the graph is at parity."""
        measured = {
            "rotation_values": self.max_abs["rotation_values"],
            "xy": self.max_abs["xy"],
            "z_relative": self.max_abs["z_relative"],
            "pose_rotation_deg": self.poses["rotation_deg_max"],
            "pose_translation_mm": self.poses["translation_mm_max"],
        }
        return [f"{k} {v:.3g} > {self.tolerance[k]:.3g}" for k, v in measured.items() if not v <= self.tolerance[k]]

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self), "passed": not self.failures, "failures": self.failures}


@torch.no_grad()
def check_parity(
    model: PICO, session, dataset: PICODataset, batch_size: int = 8, progress: bool = False
) -> ParityReport:
    """PyTorch's decoder-free forward against the ONNX session on every frame of ``dataset``."""
    model = model.eval().float()
    diffs: dict[str, list[float]] = {"rotation_values": [], "xy": [], "z_relative": []}
    P_torch, P_onnx = [], []
    loader = DataLoader(dataset, batch_size=batch_size, shuffle=False)
    for batch in tqdm(loader, desc="parity", disable=not progress, leave=False):
        ref = model.forward_pose(batch["image"])
        got = run_pose(session, batch["image"].numpy())
        rot = "rot_raw" if "rot_raw" in got else "R"
        diffs["rotation_values"].append(float((got[rot] - ref[rot]).abs().max()))
        diffs["xy"].append(float((got["xy"] - ref["xy"]).abs().max()))
        diffs["z_relative"].append(float(((got["z"] - ref["z"]).abs() / ref["z"].abs()).max()))
        P_torch.append(predicted_pose(ref, batch).double())
        P_onnx.append(predicted_pose(got, batch).double())
    difference = pose_difference(torch.cat(P_torch).numpy(), torch.cat(P_onnx).numpy())
    return ParityReport(len(dataset), {k: max(v) for k, v in diffs.items()}, difference.summary())


def predict_poses_onnx(session, dataset: PICODataset, batch_size: int = 16, progress: bool = False) -> np.ndarray:
    """P_pred (N,3,4) mm of the ONNX pose graph over ``dataset`` (its crops), decoded by `predicted_pose`."""
    poses = []
    loader = DataLoader(dataset, batch_size=batch_size, shuffle=False)
    for batch in tqdm(loader, desc="poses (onnx)", disable=not progress, leave=False):
        poses.append(predicted_pose(run_pose(session, batch["image"].numpy()), batch).double())
    return torch.cat(poses).numpy()
