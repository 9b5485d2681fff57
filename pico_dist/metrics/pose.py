"""Official SurgRIPE / PICO pose metrics (docs/design/metrics.md), numpy, in the style of bop_toolkit's
``pose_error.py``.

Conventions: ``x_cam = R @ x_model + t`` (OpenCV camera, +z forward), rotations R (3,3), translations t (3,) in
mm, model points (M,3) in mm, intrinsics K (3,3) in px. Every per-frame function is vectorised over a leading
frame axis: pass R (N,3,3), t (N,3) and get (N,) back (a single frame without the leading axis gives a 0-d
array). Computation is in float64.

Per-frame quantities (then the mean over frames):

- ``trans_error_mm   = ‖t_gt − t_pred‖``
- ``rot_error_deg    = degrees(arccos(clip((min(tr(R_pred R_gtᵀ), 3) − 1) / 2, −1, 1)))``
- ``rot_error_sym_deg = min over S in G of rot_error(R_pred, R_gt S)``: the same error up to the model's symmetry
  group G (rotations of the model frame that map ``joint.npy`` onto itself, `pico_dist.geometry.symmetry`; the
  identity alone for an asymmetric model, when it equals ``rot_error_deg``). Not an official metric.
- ``add_distance_mm  = mean_i ‖(R_p x_i + t_p) − (R_g x_i + t_g)‖``; ADD(10%) passes when ``< 0.1·diameter``
- ``adds_distance_mm = mean over ground-truth points of the distance to the nearest predicted point``
- ``proj2d_distance_px = mean_i ‖π(K, R_p x_i + t_p) − π(K, R_g x_i + t_g)‖``; passes when ``< 5 px``
- cmd5 passes when ``trans_error < 5 mm and rot_error < 5°``
- ``xy_error_mm = ‖t_gt[:2] − t_pred[:2]‖``, ``z_error_mm = |t_gt[2] − t_pred[2]|`` (error analysis)

All thresholds are strict (``<``): a frame exactly at the threshold fails.
"""

from __future__ import annotations

import hashlib
import math
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from types import MappingProxyType

import numpy as np
from scipy.spatial import cKDTree

from pico_dist.geometry.nearest import KDTree, leaf_order, nearest, point_tree
from pico_dist.geometry.so3 import orthonormality_error, rotation_flags

__all__ = [
    "PER_FRAME_KEYS",
    "PoseMetrics",
    "add_distance_mm",
    "add_pass",
    "adds_distance_mm",
    "average_ranks",
    "cmd_pass",
    "pose_metrics",
    "proj2d_distance_px",
    "proj2d_pass",
    "rot_error_deg",
    "rot_error_sym_deg",
    "spearman",
    "trans_error_mm",
    "xy_error_mm",
    "z_error_mm",
]

#: Keys of `PoseMetrics.per_frame`, in CSV column order.
PER_FRAME_KEYS = (
    "trans_error_mm",
    "rot_error_deg",
    "rot_error_sym_deg",
    "add_mm",
    "adds_mm",
    "proj2d_px",
    "xy_error_mm",
    "z_error_mm",
)

ADD_FRACTION = 0.1
PROJ2D_THRESHOLD_PX = 5.0
CMD_MAX_MM = 5.0
CMD_MAX_DEG = 5.0
ROTATION_TOL = 1e-3  # on max|RᵀR − I| of R_gt (pico_dist.geometry.so3)


# --------------------------------------------------------------------------------------------------------------
# shape helpers


def _check_tail(name: str, a: np.ndarray, tail: tuple[int, ...]) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim < len(tail) or a.shape[a.ndim - len(tail) :] != tail:
        want = "(N," + ",".join(map(str, tail)) + ")"
        raise ValueError(f"{name} must have shape {want} (or {tail}), got {a.shape}")
    return a


def _check_rt(R: np.ndarray, t: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    R = _check_tail(f"R_{name}", R, (3, 3))
    t = _check_tail(f"t_{name}", t, (3,))
    if R.shape[:-2] != t.shape[:-1]:
        raise ValueError(f"R_{name} {R.shape} and t_{name} {t.shape} disagree on the number of frames")
    return R, t


def _check_points(pts: np.ndarray) -> np.ndarray:
    pts = np.asarray(pts, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] == 0:
        raise ValueError(f"model points must have shape (M,3) with M >= 1, got {pts.shape}")
    return pts


def _transform(R: np.ndarray, t: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """R (...,3,3), t (...,3), pts (M,3) -> (...,M,3) camera points mm."""
    return pts @ np.swapaxes(R, -1, -2) + t[..., None, :]


# --------------------------------------------------------------------------------------------------------------
# per-frame errors


def trans_error_mm(t_pred: np.ndarray, t_gt: np.ndarray) -> np.ndarray:
    """Translation error ``‖t_gt − t_pred‖``: t_pred, t_gt (N,3) mm -> (N,) mm."""
    t_pred = _check_tail("t_pred", t_pred, (3,))
    t_gt = _check_tail("t_gt", t_gt, (3,))
    return np.linalg.norm(t_gt - t_pred, axis=-1)


def rot_error_deg(R_pred: np.ndarray, R_gt: np.ndarray) -> np.ndarray:
    """Geodesic rotation error: R_pred, R_gt (N,3,3) -> (N,) degrees in [0, 180].

    ``degrees(arccos(clip((min(tr(R_pred R_gtᵀ), 3) − 1) / 2, −1, 1)))``; the ``min``/``clip`` keep
    ``rot_error(R, R)`` at exactly 0 (no NaN) when rounding pushes the trace above 3. Near 180° arccos is
    ill-conditioned: float64 rounding of R gives errors of order 1e-6°.
    """
    R_pred = _check_tail("R_pred", R_pred, (3, 3))
    R_gt = _check_tail("R_gt", R_gt, (3, 3))
    trace = np.sum(R_pred * R_gt, axis=(-2, -1))  # tr(A Bᵀ) = Σ_ij A_ij B_ij
    cos = np.clip((np.minimum(trace, 3.0) - 1.0) / 2.0, -1.0, 1.0)
    return np.degrees(np.arccos(cos))


def rot_error_sym_deg(R_pred: np.ndarray, R_gt: np.ndarray, symmetries: np.ndarray | None = None) -> np.ndarray:
    """Symmetry-aware rotation error: R_pred, R_gt (N,3,3), symmetries (G,3,3) model-frame rotations (the
    identity among them) -> (N,) degrees, ``min_S rot_error_deg(R_pred, R_gt S)``. ``None``: the identity alone."""
    R_pred = _check_tail("R_pred", R_pred, (3, 3))
    R_gt = _check_tail("R_gt", R_gt, (3, 3))
    if symmetries is None:
        return rot_error_deg(R_pred, R_gt)
    G = _check_tail("symmetries", symmetries, (3, 3)).reshape(-1, 3, 3)
    equivalent = R_gt[..., None, :, :] @ G  # (N,G,3,3): the ground truth turned by each symmetry
    return rot_error_deg(R_pred[..., None, :, :], equivalent).min(axis=-1)


def add_distance_mm(
    R_pred: np.ndarray, t_pred: np.ndarray, R_gt: np.ndarray, t_gt: np.ndarray, pts: np.ndarray
) -> np.ndarray:
    """ADD: mean distance between corresponding model points under the two poses.

    R (N,3,3), t (N,3) mm, pts (M,3) mm -> (N,) mm: ``mean_i ‖(R_p x_i + t_p) − (R_g x_i + t_g)‖``.
    """
    R_pred, t_pred = _check_rt(R_pred, t_pred, "pred")
    R_gt, t_gt = _check_rt(R_gt, t_gt, "gt")
    pts = _check_points(pts)
    diff = _transform(R_pred, t_pred, pts) - _transform(R_gt, t_gt, pts)
    return np.linalg.norm(diff, axis=-1).mean(axis=-1)


def adds_distance_mm(
    R_pred: np.ndarray, t_pred: np.ndarray, R_gt: np.ndarray, t_gt: np.ndarray, pts: np.ndarray
) -> np.ndarray:
    """ADD-S: for each ground-truth-transformed point, the distance to the nearest predicted-transformed point.

    R (N,3,3), t (N,3) mm, pts (M,3) mm -> (N,) mm, the mean over the M points. Always ``0 <= ADD-S <= ADD``.

    The organisers build a KD-tree of the predicted points for every frame. A rigid map keeps distances, so the
    same nearest neighbours are found in ONE KD-tree of the model points (model frame, cached per points array)
    queried with the ground-truth points mapped into the predicted model frame, ``x ↦ R_pᵀ(R_g x + t_g − t_p)``;
    the distances are then taken in the camera frame, as the organisers compute them. Frames whose R_pred is not
    orthonormal (``max|RᵀR − I| >= 1e-6``: a raw network output, or a float32 SVD's a little past the bound) take
    a tree of their own predicted points.
    """
    batch, Rp, tp, Rg, tg, pts = _adds_frames(R_pred, t_pred, R_gt, t_gt, pts)
    with np.errstate(invalid="ignore"):
        rigid = orthonormality_error(Rp) < _RIGID_ATOL
    out = np.empty(len(Rp), dtype=np.float64)
    if rigid.any():
        tree, model = _model_tree(pts)
        for i in np.flatnonzero(rigid):
            X_gt = model @ Rg[i].T + tg[i]  # ground truth in the camera frame (model points in the tree's order)
            _, j = nearest(tree, (X_gt - tp[i]) @ Rp[i])  # row-vector form of R_pᵀ(X − t_p)
            out[i] = np.linalg.norm(model[j] @ Rp[i].T + tp[i] - X_gt, axis=-1).mean()
    for i in np.flatnonzero(~rigid):
        out[i] = _adds_one_frame(Rp[i], tp[i], Rg[i], tg[i], pts)
    return out.reshape(batch)


def _adds_frames(
    R_pred: np.ndarray, t_pred: np.ndarray, R_gt: np.ndarray, t_gt: np.ndarray, pts: np.ndarray
) -> tuple[tuple[int, ...], np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """ADD-S's inputs checked, the poses broadcast to one batch and flattened: (batch shape, R_pred (F,3,3),
    t_pred (F,3) mm, R_gt (F,3,3), t_gt (F,3) mm, pts (M,3) mm)."""
    R_pred, t_pred = _check_rt(R_pred, t_pred, "pred")
    R_gt, t_gt = _check_rt(R_gt, t_gt, "gt")
    pts = _check_points(pts)
    batch = np.broadcast_shapes(R_pred.shape[:-2], R_gt.shape[:-2])
    Rp, tp = np.broadcast_to(R_pred, (*batch, 3, 3)).reshape(-1, 3, 3), np.broadcast_to(t_pred, (*batch, 3))
    Rg, tg = np.broadcast_to(R_gt, (*batch, 3, 3)).reshape(-1, 3, 3), np.broadcast_to(t_gt, (*batch, 3))
    return batch, Rp, tp.reshape(-1, 3), Rg, tg.reshape(-1, 3), pts


#: R_pred counts as rigid for the model-frame ADD-S below this ``max|RᵀR − I|`` (a float32 SVD's output can be past it).
_RIGID_ATOL = 1e-6
_TREE_CACHE: OrderedDict[tuple[tuple[int, ...], bytes], tuple[KDTree, np.ndarray]] = OrderedDict()
_TREE_CACHE_SIZE = 4


def _model_tree(pts: np.ndarray) -> tuple[KDTree, np.ndarray]:
    """(KD-tree of pts (M,3), pts in the order the tree indexes), for the model-frame ADD-S, cached by the points'
    bytes.

    The points are put in `leaf_order` first, and the ground-truth points are queried in that order (cache
    friendly; `benchmarks/nearest_points.py` measures the order against the file's).
    """
    pts = np.ascontiguousarray(pts, dtype=np.float64)
    key = (pts.shape, hashlib.blake2b(pts.tobytes(), digest_size=16).digest())
    hit = _TREE_CACHE.get(key)
    if hit is None:
        ordered = leaf_order(pts)
        hit = (point_tree(ordered), ordered)
        _TREE_CACHE[key] = hit
        while len(_TREE_CACHE) > _TREE_CACHE_SIZE:
            _TREE_CACHE.popitem(last=False)
    else:
        _TREE_CACHE.move_to_end(key)
    return hit


def _adds_one_frame(
    R_pred: np.ndarray, t_pred: np.ndarray, R_gt: np.ndarray, t_gt: np.ndarray, pts: np.ndarray
) -> float:
    """ADD-S of one frame with a KD-tree of its predicted points, queried with the ground-truth points (the
    organisers' way), for an R_pred that is not a rotation."""
    dist, _ = nearest(point_tree(_transform(R_pred, t_pred, pts)), _transform(R_gt, t_gt, pts))
    return float(np.mean(dist))


def _adds_one_frame_reference(
    R_pred: np.ndarray, t_pred: np.ndarray, R_gt: np.ndarray, t_gt: np.ndarray, pts: np.ndarray
) -> float:
    """ADD-S of one frame the organisers' way: a KD-tree of the predicted points, queried with the ground truth."""
    dist, _ = cKDTree(_transform(R_pred, t_pred, pts)).query(_transform(R_gt, t_gt, pts), k=1, workers=-1)
    return float(np.mean(dist))


def _adds_distance_mm_reference(
    R_pred: np.ndarray, t_pred: np.ndarray, R_gt: np.ndarray, t_gt: np.ndarray, pts: np.ndarray
) -> np.ndarray:
    """`adds_distance_mm` with one KD-tree per frame (the organisers' way): the reference its tests compare with."""
    batch, Rp, tp, Rg, tg, pts = _adds_frames(R_pred, t_pred, R_gt, t_gt, pts)
    out = [_adds_one_frame_reference(Rp[i], tp[i], Rg[i], tg[i], pts) for i in range(len(Rp))]
    return np.asarray(out, dtype=np.float64).reshape(batch)


def _project(X_cam: np.ndarray, K: np.ndarray) -> np.ndarray:
    """X_cam (...,M,3) mm, K (...,3,3) -> uv (...,M,2) px. No clamping of z (points at z <= 0 give inf/garbage)."""
    x = X_cam @ np.swapaxes(K, -1, -2)
    with np.errstate(divide="ignore", invalid="ignore"):
        return x[..., :2] / x[..., 2:3]


def proj2d_distance_px(
    R_pred: np.ndarray, t_pred: np.ndarray, R_gt: np.ndarray, t_gt: np.ndarray, pts: np.ndarray, K: np.ndarray
) -> np.ndarray:
    """Mean 2D distance of the projected model points: R (N,3,3), t (N,3) mm, pts (M,3) mm, K (3,3) or (N,3,3) px
    -> (N,) px. Not clamped: a prediction that puts points at or behind the camera plane gives inf/NaN, which
    fails the 5 px threshold."""
    R_pred, t_pred = _check_rt(R_pred, t_pred, "pred")
    R_gt, t_gt = _check_rt(R_gt, t_gt, "gt")
    pts = _check_points(pts)
    K = _check_tail("K", K, (3, 3))
    # X (N,M,3) @ Kᵀ (3,3) or (N,3,3): matmul batches over N in both cases
    uv_pred = _project(_transform(R_pred, t_pred, pts), K)
    uv_gt = _project(_transform(R_gt, t_gt, pts), K)
    with np.errstate(invalid="ignore"):
        return np.linalg.norm(uv_pred - uv_gt, axis=-1).mean(axis=-1)


def xy_error_mm(t_pred: np.ndarray, t_gt: np.ndarray) -> np.ndarray:
    """Image-plane part of the translation error ``‖t_gt[:2] − t_pred[:2]‖``: (N,3) mm -> (N,) mm."""
    t_pred = _check_tail("t_pred", t_pred, (3,))
    t_gt = _check_tail("t_gt", t_gt, (3,))
    return np.linalg.norm(t_gt[..., :2] - t_pred[..., :2], axis=-1)


def z_error_mm(t_pred: np.ndarray, t_gt: np.ndarray) -> np.ndarray:
    """Depth part of the translation error ``|t_gt[2] − t_pred[2]|``: (N,3) mm -> (N,) mm."""
    t_pred = _check_tail("t_pred", t_pred, (3,))
    t_gt = _check_tail("t_gt", t_gt, (3,))
    return np.abs(t_gt[..., 2] - t_pred[..., 2])


# --------------------------------------------------------------------------------------------------------------
# thresholds (strict)


def add_pass(distance_mm: np.ndarray, diameter_mm: float, fraction: float = ADD_FRACTION) -> np.ndarray:
    """ADD / ADD-S accuracy per frame: ``distance_mm < fraction · diameter_mm`` (default 10 %) -> bool (N,)."""
    return np.asarray(distance_mm, dtype=np.float64) < fraction * float(diameter_mm)


def proj2d_pass(distance_px: np.ndarray, threshold_px: float = PROJ2D_THRESHOLD_PX) -> np.ndarray:
    """2D projection accuracy per frame: ``distance_px < threshold_px`` (default 5 px) -> bool (N,)."""
    return np.asarray(distance_px, dtype=np.float64) < threshold_px


def cmd_pass(
    trans_error_mm: np.ndarray, rot_error_deg: np.ndarray, max_mm: float = CMD_MAX_MM, max_deg: float = CMD_MAX_DEG
) -> np.ndarray:
    """n cm n° accuracy per frame (default 5 mm 5°): ``trans < max_mm and rot < max_deg`` -> bool (N,)."""
    trans = np.asarray(trans_error_mm, dtype=np.float64)
    rot = np.asarray(rot_error_deg, dtype=np.float64)
    return (trans < max_mm) & (rot < max_deg)


# --------------------------------------------------------------------------------------------------------------
# correlation


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman rank correlation of two (N,) series; NaN (silently) when N < 2, a series is constant, or a value
    is not finite."""
    a = np.asarray(a, dtype=np.float64).reshape(-1)
    b = np.asarray(b, dtype=np.float64).reshape(-1)
    if a.shape != b.shape:
        raise ValueError(f"spearman needs two series of the same length, got {a.shape} and {b.shape}")
    if a.size < 2 or not (np.isfinite(a).all() and np.isfinite(b).all()):
        return math.nan
    if np.all(a == a[0]) or np.all(b == b[0]):
        return math.nan
    return float(np.corrcoef(average_ranks(a), average_ranks(b))[0, 1])


def average_ranks(x: np.ndarray) -> np.ndarray:
    """The 1-based ranks (N,) of the values x (N,), tied values sharing the mean of their ranks: scipy.stats'
    ``rankdata(x, "average")`` (tested equal), written here because validation computes a Spearman correlation every
    epoch, and importing scipy.stats (with the scipy.optimize it pulls in) would slow every training process's start
    (benchmarks/process_start.py measures it)."""
    x = np.asarray(x, dtype=np.float64).reshape(-1)
    order = np.argsort(x, kind="stable")
    ordered = x[order]
    starts_group = np.r_[True, ordered[1:] != ordered[:-1]]
    starts = np.flatnonzero(starts_group)
    ends = np.r_[starts[1:], len(x)]  # one past each group's last position (0-based)
    ranks = np.empty(len(x), dtype=np.float64)
    ranks[order] = ((starts + 1 + ends) / 2.0)[np.cumsum(starts_group) - 1]  # the mean of ranks starts+1 .. ends
    return ranks


# --------------------------------------------------------------------------------------------------------------
# top level


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class PoseMetrics:
    """Means over ``n_frames`` frames of the official metrics (docs/design/metrics.md); accuracies are fractions in
    [0, 1].

    ``per_frame`` maps each name in `PER_FRAME_KEYS` to a read-only (N,) array; ``per_frame_pass`` maps
    ``add_10``, ``adds_10``, ``proj2d_5px``, ``cmd5`` to read-only (N,) bool arrays.
    """

    trans_error_mm: float
    rot_error_deg: float
    rot_error_sym_deg: float
    add_10: float
    add_mean_mm: float
    adds_10: float
    adds_mean_mm: float
    proj2d_5px: float
    cmd5: float
    xy_error_mm: float
    z_error_mm: float
    spearman_z_add: float
    spearman_xy_add: float
    n_frames: int
    per_frame: Mapping[str, np.ndarray] = field(repr=False)
    per_frame_pass: Mapping[str, np.ndarray] = field(repr=False)

    def as_dict(self) -> dict[str, float]:
        """The scalar fields as a flat ``{name: float}`` (n_frames included), e.g. for ``mlflow.log_metrics``."""
        return {f.name: float(getattr(self, f.name)) for f in fields(self) if f.name not in _MAPPING_FIELDS}

    def per_frame_table(self) -> list[dict[str, float | int | bool]]:
        """One dict per frame: ``frame`` index, every `PER_FRAME_KEYS` value, and the pass flags (for CSV)."""
        rows: list[dict[str, float | int | bool]] = []
        for i in range(self.n_frames):
            row: dict[str, float | int | bool] = {"frame": i}
            row.update({k: float(v[i]) for k, v in self.per_frame.items()})
            row.update({k: bool(v[i]) for k, v in self.per_frame_pass.items()})
            rows.append(row)
        return rows


_MAPPING_FIELDS = ("per_frame", "per_frame_pass")


def _check_pose_batch(name: str, P: np.ndarray) -> np.ndarray:
    P = np.asarray(P, dtype=np.float64)
    if P.ndim != 3 or P.shape[1:] != (3, 4):
        hint = " (a bare rotation where a [R|t] pose belongs?)" if P.shape[-2:] == (3, 3) else ""
        raise ValueError(f"{name} must be (N,3,4) [R|t] poses, got shape {P.shape}{hint}")
    if P.shape[0] == 0:
        raise ValueError(f"{name} holds no frames (N == 0); metrics need at least one frame")
    bad = ~np.isfinite(P).all(axis=(1, 2))
    if bad.any():
        raise ValueError(f"{name} has non-finite values (NaN/inf) in frames {np.flatnonzero(bad)[:10].tolist()}")
    return P


def _check_model_points(model_points: np.ndarray) -> np.ndarray:
    pts = np.asarray(model_points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"model_points must have shape (M,3), got {pts.shape}")
    if pts.shape[0] == 0:
        raise ValueError("model_points is empty (M == 0)")
    if not np.isfinite(pts).all():
        raise ValueError("model_points has non-finite values (NaN/inf)")
    return pts


def _check_diameter(diameter_mm: float) -> float:
    d = float(diameter_mm)
    if not (math.isfinite(d) and d > 0):
        raise ValueError(f"diameter_mm must be a positive finite number, got {diameter_mm!r}")
    return d


def _check_K(K: np.ndarray, n: int) -> np.ndarray:
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) and K.shape != (n, 3, 3):
        raise ValueError(f"K must be (3,3) or (N,3,3) with N={n}, got {K.shape}")
    if not np.isfinite(K).all():
        raise ValueError("K has non-finite values (NaN/inf)")
    return K


def _check_gt_rotations(R_gt: np.ndarray) -> None:
    """ValueError naming the frames whose ground-truth rotation is no rotation (`ROTATION_TOL`) or a reflection."""
    orthonormal, proper = rotation_flags(R_gt, ROTATION_TOL)
    bad = np.flatnonzero(~orthonormal)
    if bad.size:
        raise ValueError(
            f"R_gt is not a rotation (max|RᵀR − I| >= {ROTATION_TOL}) in frames {bad[:10].tolist()} "
            f"(max deviation {orthonormality_error(R_gt).max():.3g})"
        )
    refl = np.flatnonzero(~proper)
    if refl.size:
        raise ValueError(f"R_gt is a reflection (det <= 0), not a rotation, in frames {refl[:10].tolist()}")


def _per_frame_errors(
    P_pred: np.ndarray, P_gt: np.ndarray, pts: np.ndarray, K: np.ndarray, symmetries: np.ndarray | None
) -> dict[str, np.ndarray]:
    """Every `PER_FRAME_KEYS` error (N,) of checked poses (`pose_metrics` checks them)."""
    R_pred, t_pred = P_pred[:, :, :3], P_pred[:, :, 3]
    R_gt, t_gt = P_gt[:, :, :3], P_gt[:, :, 3]
    return {
        "trans_error_mm": trans_error_mm(t_pred, t_gt),
        "rot_error_deg": rot_error_deg(R_pred, R_gt),
        "rot_error_sym_deg": rot_error_sym_deg(R_pred, R_gt, symmetries),
        "add_mm": add_distance_mm(R_pred, t_pred, R_gt, t_gt, pts),
        "adds_mm": adds_distance_mm(R_pred, t_pred, R_gt, t_gt, pts),
        "proj2d_px": proj2d_distance_px(R_pred, t_pred, R_gt, t_gt, pts, K),
        "xy_error_mm": xy_error_mm(t_pred, t_gt),
        "z_error_mm": z_error_mm(t_pred, t_gt),
    }


def _pass_flags(per: Mapping[str, np.ndarray], diameter_mm: float) -> dict[str, np.ndarray]:
    """The strict thresholds' flags (N,) of `_per_frame_errors`: ``add_10``, ``adds_10``, ``proj2d_5px``, ``cmd5``."""
    return {
        "add_10": add_pass(per["add_mm"], diameter_mm),
        "adds_10": add_pass(per["adds_mm"], diameter_mm),
        "proj2d_5px": proj2d_pass(per["proj2d_px"]),
        "cmd5": cmd_pass(per["trans_error_mm"], per["rot_error_deg"]),
    }


def _summary(per: Mapping[str, np.ndarray], passes: Mapping[str, np.ndarray], n: int) -> PoseMetrics:
    """The means (and Spearman correlations) of the per-frame errors and flags, with read-only copies of both."""
    return PoseMetrics(
        trans_error_mm=float(per["trans_error_mm"].mean()),
        rot_error_deg=float(per["rot_error_deg"].mean()),
        rot_error_sym_deg=float(per["rot_error_sym_deg"].mean()),
        add_10=float(passes["add_10"].mean()),
        add_mean_mm=float(per["add_mm"].mean()),
        adds_10=float(passes["adds_10"].mean()),
        adds_mean_mm=float(per["adds_mm"].mean()),
        proj2d_5px=float(passes["proj2d_5px"].mean()),
        cmd5=float(passes["cmd5"].mean()),
        xy_error_mm=float(per["xy_error_mm"].mean()),
        z_error_mm=float(per["z_error_mm"].mean()),
        spearman_z_add=spearman(per["z_error_mm"], per["add_mm"]),
        spearman_xy_add=spearman(per["xy_error_mm"], per["add_mm"]),
        n_frames=n,
        per_frame=MappingProxyType({k: _readonly(v) for k, v in per.items()}),
        per_frame_pass=MappingProxyType({k: _readonly(v) for k, v in passes.items()}),
    )


def pose_metrics(
    P_pred: np.ndarray,
    P_gt: np.ndarray,
    model_points: np.ndarray,
    diameter_mm: float,
    K: np.ndarray,
    symmetries: np.ndarray | None = None,
) -> PoseMetrics:
    """All official metrics for N frames, and the symmetry-aware rotation error.

    P_pred, P_gt (N,3,4) [R|t] poses, t in mm; model_points (M,3) mm; diameter_mm the model diameter (ADD
    threshold 0.1·diameter); K (3,3) or (N,3,3) px; symmetries (G,3,3) the model's symmetry group for
    ``rot_error_sym_deg`` (None: the identity alone; `SurgRIPESplit.symmetries` finds it from joint.npy).
    R_gt must be a rotation (`pico_dist.geometry.so3` with atol 1e-3: max|RᵀR − I| < 1e-3, det > 0); R_pred
    need only be finite. Raises ValueError naming the problem for any malformed input.
    """
    P_pred = _check_pose_batch("P_pred", P_pred)
    P_gt = _check_pose_batch("P_gt", P_gt)
    n = P_pred.shape[0]
    if P_gt.shape[0] != n:
        raise ValueError(f"P_pred has {n} frames but P_gt has {P_gt.shape[0]}")
    pts = _check_model_points(model_points)
    d = _check_diameter(diameter_mm)
    K = _check_K(K, n)
    _check_gt_rotations(P_gt[:, :, :3])
    per = _per_frame_errors(P_pred, P_gt, pts, K, symmetries)
    return _summary(per, _pass_flags(per, d), n)
