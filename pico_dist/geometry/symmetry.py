"""Self-similarity and the symmetry group of a rigid model's points (``joint.npy``).

A rotation ``S`` about the points' centroid ``c`` is a *symmetry* when it maps the point set onto itself: the
mean nearest-neighbour residual ``mean_i min_j ‖S (x_i − c) + c − x_j‖`` (mm) is as small as the sampling of
the surface allows. Two poses ``R`` and ``R S`` (with the matching translation) then give the same picture, so
their rotation labels cannot be told apart from the image.

- `nn_residual_mm`: the residual of given rotations (the measure above).
- `self_similarity`: the smallest residual over rotations of at least ``min_angle_deg`` about any axis: a fine
  grid of axes (Fibonacci sphere) and angles, then a local refinement of the best candidates. A model whose
  self-similarity is well above its sampling floor has no symmetry but the identity.
- `symmetry_group`: the discrete rotations whose residual is under a tolerance (the identity alone for an
  asymmetric model), used by the symmetry-aware rotation error.

Rotations act on column vectors in the model frame (``x_cam = R x_model + t``); angles in degrees.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

#: Group tolerance as a fraction of the model diameter, added to the sampling floor (see `symmetry_group`).
DEFAULT_TOL_FRACTION = 0.01


def fibonacci_sphere(n: int) -> np.ndarray:
    """(n,3) unit vectors spread evenly over the sphere (golden-angle spiral)."""
    if n < 1:
        raise ValueError(f"need at least one axis, got n={n}")
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    phi = np.pi * (1.0 + 5.0**0.5) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def rotation_grid(min_angle_deg: float = 30.0, n_axes: int = 400, angle_step_deg: float = 5.0) -> np.ndarray:
    """(N,3,3) rotations about ``n_axes`` axes over the whole sphere by angles from ``min_angle_deg`` to 180°.

    The whole sphere of axes with positive angles covers negative angles too (a rotation by −θ about a is one by θ
    about −a).
    """
    if not 0.0 < min_angle_deg <= 180.0:
        raise ValueError(f"min_angle_deg must be in (0, 180], got {min_angle_deg}")
    axes = fibonacci_sphere(n_axes)
    angles = np.radians(np.arange(min_angle_deg, 180.0 + 1e-9, angle_step_deg))
    rotvecs = (axes[:, None, :] * angles[None, :, None]).reshape(-1, 3)
    return Rotation.from_rotvec(rotvecs).as_matrix()


def _query_points(points: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """A fixed random subset (at most n) of points (N,3)."""
    if len(points) <= n:
        return points
    return points[np.random.default_rng(seed).choice(len(points), n, replace=False)]


def _check_points(points: np.ndarray) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 4 or not np.isfinite(points).all():
        raise ValueError(f"model points must be finite (N,3) with N >= 4, got shape {points.shape}")
    return points


def nn_residual_mm(
    points: np.ndarray, rotations: np.ndarray, n_query: int = 2048, tree: cKDTree | None = None
) -> np.ndarray:
    """Mean nearest-neighbour residual (mm) of points (N,3) mm rotated about their centroid by rotations (K,3,3).

    ``mean_i min_j ‖S (q_i − c) + c − x_j‖`` over a fixed subset q of ``n_query`` points (all points as
    candidates x_j); returns (K,) mm. The identity gives 0.
    """
    points = _check_points(points)
    rotations = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
    c = points.mean(axis=0)
    tree = tree or cKDTree(points - c)
    q = _query_points(points, n_query) - c
    moved = np.einsum("kab,nb->kna", rotations, q).reshape(-1, 3)
    dist, _ = tree.query(moved, k=1, workers=-1)
    return dist.reshape(len(rotations), len(q)).mean(axis=1)


def sampling_floor_mm(points: np.ndarray, n_query: int = 2048) -> float:
    """Mean distance (mm) from a point to its nearest *other* point: the residual that two samplings of the same
    surface have, i.e. what an exact symmetry gives at best."""
    points = _check_points(points)
    q = _query_points(points, n_query)
    dist, _ = cKDTree(points).query(q, k=2, workers=-1)
    return float(dist[:, 1].mean())


def _angle_deg(R: np.ndarray) -> np.ndarray:
    """Rotation angle (...) degrees of R (...,3,3)."""
    tr = np.trace(R, axis1=-2, axis2=-1)
    return np.degrees(np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0)))


@dataclass(frozen=True)
class SelfSimilarity:
    """The most self-similar rotation of at least ``min_angle_deg``: ``residual_mm`` its mean nearest-neighbour
    residual, ``R`` (3,3), ``axis`` (3,) unit, ``angle_deg``; ``floor_mm`` the sampling floor."""

    residual_mm: float
    R: np.ndarray
    axis: np.ndarray
    angle_deg: float
    min_angle_deg: float
    floor_mm: float


def _distinct_minima(R_grid: np.ndarray, res: np.ndarray, k: int, min_sep_deg: float) -> list[int]:
    """Indices of the ``k`` lowest residuals whose rotations are at least ``min_sep_deg`` apart."""
    picked: list[int] = []
    for i in np.argsort(res):
        if all(_angle_deg(R_grid[i] @ R_grid[j].T) >= min_sep_deg for j in picked):
            picked.append(int(i))
        if len(picked) == k:
            break
    return picked


def _refine(
    points: np.ndarray, tree: cKDTree, R0: np.ndarray, min_angle_deg: float, n_query: int
) -> tuple[float, np.ndarray]:
    """Local minimum (residual mm, R) near R0 among rotations of at least ``min_angle_deg`` (Nelder-Mead on the
    rotation vector; the angle is clamped to [min_angle_deg, 180°])."""
    lo = np.radians(min_angle_deg)

    def to_R(v: np.ndarray) -> np.ndarray:
        angle = np.linalg.norm(v)
        axis = v / angle if angle > 1e-12 else np.array([0.0, 0.0, 1.0])
        return Rotation.from_rotvec(axis * np.clip(angle, lo, np.pi)).as_matrix()

    def f(v: np.ndarray) -> float:
        return float(nn_residual_mm(points, to_R(v)[None], n_query, tree)[0])

    v0 = Rotation.from_matrix(R0).as_rotvec()
    opt = minimize(f, v0, method="Nelder-Mead", options={"xatol": 1e-3, "fatol": 1e-4, "maxiter": 200})
    R = to_R(opt.x)
    return f(opt.x), R


def self_similarity(
    points: np.ndarray,
    min_angle_deg: float = 30.0,
    n_axes: int = 400,
    angle_step_deg: float = 5.0,
    n_refine: int = 6,
    n_query: int = 2048,
) -> SelfSimilarity:
    """The smallest mean nearest-neighbour residual of points (N,3) mm over rotations of at least
    ``min_angle_deg`` about any axis through their centroid.

    A grid (``n_axes`` axes × angles every ``angle_step_deg``) scored on 512 points, then the ``n_refine``
    best distinct candidates refined (Nelder-Mead) and scored on ``n_query`` points.
    """
    points = _check_points(points)
    c = points.mean(axis=0)
    tree = cKDTree(points - c)
    R_grid = rotation_grid(min_angle_deg, n_axes, angle_step_deg)
    res = nn_residual_mm(points, R_grid, n_query=512, tree=tree)
    best_res, best_R = np.inf, np.eye(3)
    for i in _distinct_minima(R_grid, res, n_refine, 2 * angle_step_deg):
        r, R = _refine(points, tree, R_grid[i], min_angle_deg, n_query)
        if r < best_res:
            best_res, best_R = r, R
    rv = Rotation.from_matrix(best_R).as_rotvec()
    angle = float(np.linalg.norm(rv))
    return SelfSimilarity(
        residual_mm=float(best_res),
        R=best_R,
        axis=rv / angle,
        angle_deg=float(np.degrees(angle)),
        min_angle_deg=float(min_angle_deg),
        floor_mm=sampling_floor_mm(points, n_query),
    )


def default_symmetry_tol_mm(points: np.ndarray) -> float:
    """``DEFAULT_TOL_FRACTION`` of the bounding-box diagonal plus the sampling floor (mm)."""
    points = _check_points(points)
    diameter = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
    return DEFAULT_TOL_FRACTION * diameter + sampling_floor_mm(points)


def symmetry_group(
    points: np.ndarray,
    tol_mm: float | None = None,
    min_angle_deg: float = 30.0,
    n_axes: int = 400,
    angle_step_deg: float = 5.0,
    n_query: int = 2048,
    max_candidates: int = 24,
) -> np.ndarray:
    """(G,3,3) rotations about the centroid that map points (N,3) mm onto themselves, the identity first.

    Candidates are the grid rotations of at least ``min_angle_deg`` whose coarse residual is under 3·``tol_mm``,
    refined locally (at most ``max_candidates``, at least 4·``angle_step_deg`` apart); those whose refined
    residual is under ``tol_mm`` (default `default_symmetry_tol_mm`) are kept, one per 2·``angle_step_deg``
    neighbourhood. An asymmetric model gives the identity alone (G = 1).
    """
    points = _check_points(points)
    tol = default_symmetry_tol_mm(points) if tol_mm is None else float(tol_mm)
    c = points.mean(axis=0)
    tree = cKDTree(points - c)
    R_grid = rotation_grid(min_angle_deg, n_axes, angle_step_deg)
    res = nn_residual_mm(points, R_grid, n_query=512, tree=tree)
    group = [np.eye(3)]
    candidates = np.flatnonzero(res < 3 * tol)
    for i in _distinct_minima(R_grid[candidates], res[candidates], max_candidates, 4 * angle_step_deg):
        r, R = _refine(points, tree, R_grid[candidates[i]], min_angle_deg, n_query)
        if r < tol and all(_angle_deg(R @ G.T) >= 2 * angle_step_deg for G in group):
            group.append(R)
    return np.stack(group)
