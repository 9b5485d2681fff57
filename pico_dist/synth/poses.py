"""Pose priors of the synthetic generator: where the instrument is and how it is turned.

A pose is built from the shaft and the wrist: ``R_joint = R_shaft @ R_articulation`` about the joint origin, with
``R_shaft = frame_from_z(-proximal)`` (the shaft's +z axis points distally, from the trocar towards the wrist)
and ``R_articulation = Rz(roll) Rx(pitch) Ry(yaw)`` in the shaft frame (`articulation`). The translation puts the
joint origin at depth ``z`` on the ray of a pixel in the central part of the image.

Two priors (``pico-dist synth --pose-prior``):

- ``surgripe`` (default) models a fixed-port capture like the challenge's: per data set (tool) the shaft enters
  from one image side, its proximal direction within a cone of `SURGRIPE_CONE_DEG` about the tool's nominal
  entry (`SURGRIPE_ENTRY`: LND from the lower right, as in the organisers' sample image; MBF from the lower
  left), roll within ±`SURGRIPE_ROLL_DEG` (which excludes the twin turned 180° about the joint's axis), pitch and
  yaw within ±`SURGRIPE_WRIST_DEG` (inside the EndoWrist's limits), z in `SURGRIPE_Z_MM`.
- ``wide``: any shaft direction in the image plane (coming mostly from the camera side), any roll, pitch and yaw
  within ±70°, z 55-190 mm. The rotation label is then not a function of the image for a nearly symmetric joint.

Every sampler takes a numpy Generator and raises `PoseRejected` for a draw that violates a constraint (the shaft
must leave the image, the joint must stay inside it); the generator draws again.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

import numpy as np
from scipy.spatial.transform import Rotation

from pico_dist.constants import IMAGE_HEIGHT_PX, IMAGE_WIDTH_PX
from pico_dist.synth.instrument import SHAFT_LENGTH_MM, InstrumentModel

SIZE = (IMAGE_WIDTH_PX, IMAGE_HEIGHT_PX)  # (W, H) px
IMAGE_MARGIN_PX = 2

SURGRIPE_ENTRY: Mapping[str, tuple[float, float, float]] = MappingProxyType(
    {
        # nominal proximal shaft direction in the camera frame (x right, y down, z forward): towards the image
        # side the shaft enters from, and towards the camera (the trocar is beside the endoscope)
        "LND": (0.75, 0.5, -0.3),
        "MBF": (-0.75, 0.5, -0.3),
    }
)
SURGRIPE_CONE_DEG = 20.0
SURGRIPE_ROLL_DEG = 60.0
SURGRIPE_WRIST_DEG = 45.0
SURGRIPE_Z_MM = (50.0, 150.0)
SURGRIPE_CENTRE_FRACTION = 0.15  # the origin projects within [0.15, 0.85] of the image width and height

WIDE_Z_MM = (55.0, 190.0)
WIDE_WRIST_DEG = 70.0
WIDE_CENTRE_FRACTION = 0.12

POSE_PRIORS = ("surgripe", "wide")


class PoseRejected(Exception):
    """A sampled pose violates a constraint of the prior; draw another one."""


def frame_from_z(d: np.ndarray) -> np.ndarray:
    """A rotation (3,3) whose third column is the unit vector ``d`` (3,) (smooth away from d = ±y)."""
    d = np.asarray(d, dtype=np.float64) / np.linalg.norm(d)
    helper = np.array([0.0, 1.0, 0.0]) if abs(d[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, d)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(d, x), d], axis=1)


def articulation(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Wrist articulation (3,3) in the shaft frame: ``Rz(roll) @ Rx(pitch) @ Ry(yaw)`` (rad)."""
    return Rotation.from_euler("ZXY", [roll, pitch, yaw]).as_matrix()


def direction_in_cone(rng: np.random.Generator, axis: np.ndarray, half_angle_rad: float) -> np.ndarray:
    """A unit vector (3,) uniformly distributed (by solid angle) within ``half_angle_rad`` of ``axis`` (3,)."""
    cos_t = rng.uniform(np.cos(half_angle_rad), 1.0)
    sin_t = np.sqrt(1.0 - cos_t * cos_t)
    phi = rng.uniform(0.0, 2.0 * np.pi)
    return frame_from_z(axis) @ np.array([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t])


def project_px(K: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Camera points X (N,3) mm -> pixels (N,2)."""
    x = X @ K.T
    return x[:, :2] / x[:, 2:3]


def inside_image(uv: np.ndarray, margin: float) -> np.ndarray:
    """(N,) bool: pixels uv (N,2) at least ``margin`` px inside the image (negative: outside by at most)."""
    W, H = SIZE
    return (uv[:, 0] >= margin) & (uv[:, 0] <= W - 1 - margin) & (uv[:, 1] >= margin) & (uv[:, 1] <= H - 1 - margin)


def _origin(rng: np.random.Generator, K: np.ndarray, z_mm: tuple[float, float], centre: float) -> np.ndarray:
    """Joint origin t (3,) mm: depth uniform in z_mm, on the ray of a pixel uniform in the central image part."""
    W, H = SIZE
    z = rng.uniform(*z_mm)
    u, v = rng.uniform(centre * W, (1 - centre) * W), rng.uniform(centre * H, (1 - centre) * H)
    return z * np.linalg.solve(K, np.array([u, v, 1.0]))


def _check_shaft_leaves(K: np.ndarray, t: np.ndarray, prox: np.ndarray) -> None:
    """Raise PoseRejected unless the shaft from t along prox leaves the image (its far end, or where it reaches
    z = 25 mm, projects at least 40 px outside)."""
    length = SHAFT_LENGTH_MM if prox[2] >= 0 else min(SHAFT_LENGTH_MM, (t[2] - 25.0) / -prox[2])
    if inside_image(project_px(K, (t + length * prox)[None]), -40.0)[0]:
        raise PoseRejected("shaft ends inside the image")


def _finish(
    K: np.ndarray, inst: InstrumentModel, t: np.ndarray, prox: np.ndarray, R_art: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    _check_shaft_leaves(K, t, prox)
    R_shaft = frame_from_z(-prox)
    R = R_shaft @ R_art
    verts = inst.joint_mesh.vertices @ R.T + t
    if not inside_image(project_px(K, verts), IMAGE_MARGIN_PX).all():
        raise PoseRejected("joint leaves the image")
    return R, t, R_shaft


def sample_pose_surgripe(
    rng: np.random.Generator, K: np.ndarray, inst: InstrumentModel
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A fixed-port pose of ``inst.tool``: (R_joint (3,3), t_mm (3,), R_shaft (3,3)), or raises PoseRejected."""
    t = _origin(rng, K, SURGRIPE_Z_MM, SURGRIPE_CENTRE_FRACTION)
    prox = direction_in_cone(rng, np.asarray(SURGRIPE_ENTRY[inst.tool]), np.radians(SURGRIPE_CONE_DEG))
    roll, wrist = np.radians(SURGRIPE_ROLL_DEG), np.radians(SURGRIPE_WRIST_DEG)
    R_art = articulation(rng.uniform(-roll, roll), rng.uniform(-wrist, wrist), rng.uniform(-wrist, wrist))
    return _finish(K, inst, t, prox, R_art)


def sample_pose_wide(
    rng: np.random.Generator, K: np.ndarray, inst: InstrumentModel
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The wide prior: (R_joint (3,3), t_mm (3,), R_shaft (3,3)), or raises PoseRejected.

    The shaft's proximal direction has an image-plane part in any direction and a z part in [-0.7, 0.25]; any
    roll; pitch and yaw within ±`WIDE_WRIST_DEG`.
    """
    t = _origin(rng, K, WIDE_Z_MM, WIDE_CENTRE_FRACTION)
    phi = rng.uniform(0.0, 2.0 * np.pi)
    e = rng.uniform(-0.7, 0.25)
    prox = np.array([np.sqrt(1 - e * e) * np.cos(phi), np.sqrt(1 - e * e) * np.sin(phi), e])
    lim = np.radians(WIDE_WRIST_DEG)
    R_art = articulation(rng.uniform(0, 2 * np.pi), rng.uniform(-lim, lim), rng.uniform(-lim, lim))
    return _finish(K, inst, t, prox, R_art)


SAMPLERS = {"surgripe": sample_pose_surgripe, "wide": sample_pose_wide}


def sample_pose(
    rng: np.random.Generator, K: np.ndarray, inst: InstrumentModel, prior: str = "surgripe"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One candidate pose under ``prior`` ('surgripe' or 'wide'): (R_joint, t_mm, R_shaft), or PoseRejected."""
    if prior not in SAMPLERS:
        raise ValueError(f"unknown pose prior {prior!r}; choose one of {list(POSE_PRIORS)}")
    return SAMPLERS[prior](rng, K, inst)


def prior_ranges(prior: str) -> dict[str, object]:
    """The ranges of ``prior`` as plain values (for synth.json and benchmarks/pose_priors.py; the table in
    docs/data.md, "Pose priors")."""
    if prior == "surgripe":
        return {
            "prior": prior,
            "z_mm": list(SURGRIPE_Z_MM),
            "origin_in_image_fraction": [SURGRIPE_CENTRE_FRACTION, 1 - SURGRIPE_CENTRE_FRACTION],
            "shaft_entry_direction": {k: list(v) for k, v in SURGRIPE_ENTRY.items()},
            "shaft_cone_deg": SURGRIPE_CONE_DEG,
            "roll_deg": [-SURGRIPE_ROLL_DEG, SURGRIPE_ROLL_DEG],
            "pitch_deg": [-SURGRIPE_WRIST_DEG, SURGRIPE_WRIST_DEG],
            "yaw_deg": [-SURGRIPE_WRIST_DEG, SURGRIPE_WRIST_DEG],
        }
    if prior == "wide":
        return {
            "prior": prior,
            "z_mm": list(WIDE_Z_MM),
            "origin_in_image_fraction": [WIDE_CENTRE_FRACTION, 1 - WIDE_CENTRE_FRACTION],
            "shaft_entry_direction": "any image-plane direction, z part in [-0.7, 0.25]",
            "roll_deg": [0.0, 360.0],
            "pitch_deg": [-WIDE_WRIST_DEG, WIDE_WRIST_DEG],
            "yaw_deg": [-WIDE_WRIST_DEG, WIDE_WRIST_DEG],
        }
    raise ValueError(f"unknown pose prior {prior!r}; choose one of {list(POSE_PRIORS)}")
