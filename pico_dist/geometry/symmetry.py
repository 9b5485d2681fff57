"""Self-similarity and the symmetry group of a rigid model's points (``joint.npy``).

A rotation ``S`` about the shape's centre is a *symmetry* when it maps the point set onto itself. Two poses ``R``
and ``R S`` (with the matching translation) then give the same picture, so their rotation labels cannot be told
apart from the image, and the symmetry-aware rotation error (`pico_dist.metrics.rot_error_sym_deg`) forgives them.

**The residual** (`symmetry_residual`) is two-sided, read at a high quantile, in units of the local sampling
spacing. Every point is moved by ``S``; its distance to the nearest point of the set is divided by the spacing
where it lands (a point's spacing: the mean distance to its 6 nearest neighbours; where it lands: the largest
spacing among its 8 nearest points, so that a point landing in a gap of a sparse part next to a dense one is
measured against the sparse part). The same is done for ``S⁻¹`` (the set against the moved set), and the larger of
the two 99th percentiles is the residual. A feature that ``S`` does not map onto the shape lands where the shape
has no points, and it cannot hide under the 99th percentile unless it holds less than 1 % of the points (a mean
dilutes it: the lugged box of tests/test_symmetry.py). Dividing by the spacing keeps
the measure fair for uneven sampling (STL vertices, a part sampled 10× denser). The **sampling floor** is the same
quantile of each point's distance to its nearest *other* point: what an exact symmetry of a randomly sampled shape
gives, since a moved point is then one more random sample (an exact symmetry's residual is about one floor). An element
passes when its residual is at most ``tol``, by default ``TOL_FACTOR`` (1.5) floors, after the translation that
best aligns the moved set is fitted (so that the centre's sampling error does not count against a symmetry).

**The search** (`find_symmetry`). The centre and the principal axes are the centroid and the inertia eigenvectors
of the points weighted by their local cell size (spacing^d, d the set's dimension from local PCA: 2 on a surface, 3
in a volume), i.e. those of the sampled *shape*, whatever its sampling density. A symmetry maps the inertia tensor
onto itself, so unless the three eigenvalues are within 10 % (a cube, a sphere: then a grid over all rotations is
searched) every symmetry is a turn about a principal axis or a half-turn about an axis perpendicular to one. Those
one-parameter families (1° steps) are scored on a subset; their minima are refined (ICP: nearest neighbours both
ways, Kabsch; then soft correspondences, `_polish`), the refined angle snapped to the nearest 360°·p/n (n ≤ 12)
when within 1.5° and the snapped rotation passes (else the refined one is kept), and verified (on 8,192 points;
the final group on all points). The found set is then **closed under
composition** (each new product verified, refined where needed; a product that fails drops the worst generator
and the closure is redone) and made **exact**: an approximate finite group is averaged into an exact one
(``g ← proj_SO3(mean_h g(gh) g(h)ᵀ)`` over its multiplication table, iterated: the defect squares each step), so
its angles are exactly 360°·p/n, the axes of a D2 exactly orthogonal, products exactly elements. The whole group
is then turned onto the principal axes (Q G Qᵀ, still exact) when its axes are within 3° of them and the data fit
the turned group no worse (mean squared ratio): the principal axes of a random sample deviate from the shape's by
about as much as a refined fit does in a volume sample, and by much more on a surface, so the data decide. The
elements are as exact as the data allow: exact for an exactly symmetric sample, within the sample's own asymmetry
for random points (tests/test_symmetry.py bounds the symmetry-aware error of a pose turned 180° about a box's
axis, the box sampled in its volume and on its surface).

**A continuous axis** (a cylinder, a cone): when turns about a principal axis (or about the axis of a grid
candidate) by four unrelated angles (52.6°, 84.9°, 137.5°, 169.9°) all pass, the axis is ``continuous_axis`` and
the finite ``group`` holds what else maps the shape onto itself modulo those turns (a half-turn about a
perpendicular axis for a cylinder with equal ends). `Symmetry.metric_group` makes the whole a finite group with
turns about the axis every ``CONTINUOUS_STEP_DEG`` (2°), so that ``rot_error_sym_deg`` (the minimum over the group)
measures the error modulo turns about that axis, too large by at most 1°. A set symmetric about two axes (a sphere)
raises ValueError.

Limits: a symmetry is found when the data show it; a part sampled far more sparsely than its neighbour (16× in
area, with gaps wider than the dense part's spacing at the border) can fail it, giving a smaller group (the safe
side: ``rot_error_sym_deg`` then forgives less). Time: a symmetric set costs more than an asymmetric
one (refinement, closure), an isotropic one (a cube: the full grid) the most; `pico_dist.data.model_symmetry`
caches the result.

- `nn_residual_mm`, `self_similarity`: the mean one-sided nearest-neighbour residual (mm) and its smallest value over
  rotations of at least ``min_angle_deg``, how far a model is from any turn of 30° or more (a large value proves
  asymmetry; a small one proves nothing, which is why the group uses the residual above).

Rotations act on column vectors in the model frame (``x_cam = R x_model + t``); angles in degrees.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from pico_dist.geometry.nearest import KDTree, nearest, point_tree

#: Neighbours whose mean distance is a point's local spacing.
SPACING_K = 6
#: A moved point's distance to the set is divided by the largest spacing among its this many nearest points.
LANDING_K = 8
#: The quantile of the two-sided residual (and of the sampling floor).
QUANTILE = 0.99
#: Default tolerance: this many times the sampling floor: above what an exact symmetry of a random sample gives
#: (about one floor), below a near miss such as a 30° turn of a box sampled in its volume, where an error hides best.
TOL_FACTOR = 1.5
#: Eigenvalue spread (λ_max − λ_min) / λ_max under which the inertia is treated as isotropic (full search).
ISOTROPIC_SPREAD = 0.1
#: Refined angles within this of 360°·p/n (n ≤ SNAP_MAX_ORDER) are snapped to it.
SNAP_WITHIN_DEG = 1.5
SNAP_MAX_ORDER = 12
#: Rotations closer than this are one element: the elements searched (turns of at least 30°) are 30° or more
#: apart, and on a coarsely sampled shape (e.g. 4,000 points in a 12 mm box) refined fits of one symmetry can end
#: a few degrees apart, all passing.
SAME_DEG = 5.0
#: An element's axis within this of a principal axis is snapped onto it if the data fit the snapped group as well.
AXIS_SNAP_DEG = 3.0
#: Products past this many rotations are a continuous symmetry (or loose fits whose products drift).
MAX_ORDER = 120
#: Turns about a candidate continuous axis that must all pass: none is within 1.2° of 360°·p/n for n ≤ 12.
CONTINUOUS_TEST_DEG = (52.6, 84.9, 137.5, 169.9)
#: Step of the turns about a continuous axis in `Symmetry.metric_group`.
CONTINUOUS_STEP_DEG = 2.0
#: Candidates whose coarse residual (on a subset, before refinement) is under this many tolerances are refined.
COARSE_FACTOR = 1.5
_N_SEARCH, _N_REFINE = 512, 4096  # points scoring the candidate families / fitting each element
_N_SCORED = 512  # candidates scored on all of the search subset
_N_CHECK = 8192  # points verifying candidates during the search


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


def _angle_deg(R: np.ndarray) -> np.ndarray:
    """Rotation angle (...) degrees of R (...,3,3)."""
    tr = np.trace(R, axis1=-2, axis2=-1)
    return np.degrees(np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0)))


def _rot(axis: np.ndarray, angle_deg: float | np.ndarray) -> np.ndarray:
    """(3,3) or (M,3,3) rotation(s) by angle_deg about the unit axis (3,)."""
    angles = np.radians(np.atleast_1d(angle_deg))
    R = Rotation.from_rotvec(angles[:, None] * axis[None]).as_matrix()
    return R[0] if np.ndim(angle_deg) == 0 else R


# ------------------------------------------------------------------------------------- the mean residual (mm)


def nn_residual_mm(
    points: np.ndarray,
    rotations: np.ndarray,
    n_query: int = 2048,
    tree: KDTree | None = None,
    cap_mm: float | None = None,
) -> np.ndarray:
    """Mean one-sided nearest-neighbour residual (mm) of points (N,3) mm rotated about their centroid by
    rotations (K,3,3): ``mean_i min_j ‖S (q_i − c) + c − x_j‖`` over a fixed subset q of ``n_query`` points (all
    points as candidates x_j); returns (K,) mm. The identity gives 0. A mean: a small asymmetric part barely
    moves it (see `symmetry_residual`).

    ``cap_mm``: a distance above it counts as ``cap_mm`` (the tree stops searching there, which is what costs most
    for points moved far off the surface). Exact for a rotation none of whose points lands farther than the cap,
    as near-symmetries do; a screen, not a residual, otherwise."""
    points = _check_points(points)
    rotations = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
    c = points.mean(axis=0)
    tree = tree if tree is not None else point_tree(points - c)
    q = _query_points(points, n_query) - c
    moved = np.einsum("kab,nb->kna", rotations, q).reshape(-1, 3)
    dist, _ = nearest(tree, moved, k=1, upper_mm=np.inf if cap_mm is None else cap_mm)
    if cap_mm is not None:
        dist = np.minimum(dist, cap_mm)
    return dist.reshape(len(rotations), len(q)).mean(axis=1)


def sampling_floor_mm(points: np.ndarray, n_query: int = 2048) -> float:
    """Mean distance (mm) from a point to its nearest *other* point: the mean residual that two samplings of the
    same surface have, i.e. what an exact symmetry gives at best under `nn_residual_mm`."""
    points = _check_points(points)
    q = _query_points(points, n_query)
    dist, _ = nearest(point_tree(points), q, k=2)
    return float(dist[:, 1].mean())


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


def _refine_mean(
    points: np.ndarray, tree: KDTree, R0: np.ndarray, min_angle_deg: float, n_query: int
) -> tuple[float, np.ndarray]:
    """Local minimum (mean residual mm, R) near R0 among rotations of at least ``min_angle_deg`` (Nelder-Mead on
    the rotation vector; the angle is clamped to [min_angle_deg, 180°])."""
    lo = np.radians(min_angle_deg)

    def to_R(v: np.ndarray) -> np.ndarray:
        angle = np.linalg.norm(v)
        axis = v / angle if angle > 1e-12 else np.array([0.0, 0.0, 1.0])
        return Rotation.from_rotvec(axis * np.clip(angle, lo, np.pi)).as_matrix()

    def f(v: np.ndarray) -> float:
        return float(nn_residual_mm(points, to_R(v)[None], n_query, tree)[0])

    from scipy.optimize import minimize  # imported here: only a symmetry search needs it, not a cached result

    v0 = Rotation.from_matrix(R0).as_rotvec()
    opt = minimize(f, v0, method="Nelder-Mead", options={"xatol": 1e-3, "fatol": 1e-4, "maxiter": 200})
    return f(opt.x), to_R(opt.x)


#: The grid screen of `self_similarity` caps distances at this fraction of the bounding-box diagonal.
SCREEN_CAP = 0.1
#: The grid screen first scores every rotation on this many points, then the best `PRESCREEN_KEEP` of them (at
#: least `PRESCREEN_MIN`) on 512: the refinement gets the candidates a 512-point screen of the whole grid gives
#: (tests/test_symmetry.py checks it), for about a quarter of its work.
PRESCREEN_POINTS = 128
PRESCREEN_KEEP = 0.05
PRESCREEN_MIN = 256


def _grid_screen(points: np.ndarray, tree: KDTree, R_grid: np.ndarray, cap_mm: float) -> np.ndarray:
    """Scores (K,) mm that rank the grid R_grid (K,3,3): the capped mean residual on 512 points for the
    `PRESCREEN_KEEP` best of a `PRESCREEN_POINTS`-point screen; the rest after them (their pre-screen value plus
    ``cap_mm``, which no capped mean exceeds), in the pre-screen's order."""
    pre = nn_residual_mm(points, R_grid, n_query=PRESCREEN_POINTS, tree=tree, cap_mm=cap_mm)
    keep = min(len(R_grid), max(PRESCREEN_MIN, int(np.ceil(PRESCREEN_KEEP * len(R_grid)))))
    kept = np.argpartition(pre, keep - 1)[:keep]
    res = pre + cap_mm
    res[kept] = nn_residual_mm(points, R_grid[kept], n_query=512, tree=tree, cap_mm=cap_mm)
    return res


def self_similarity(
    points: np.ndarray,
    min_angle_deg: float = 30.0,
    n_axes: int = 400,
    angle_step_deg: float = 5.0,
    n_refine: int = 6,
    n_query: int = 2048,
) -> SelfSimilarity:
    """The smallest mean nearest-neighbour residual (`nn_residual_mm`) of points (N,3) mm over rotations of at
    least ``min_angle_deg`` about any axis through their centroid.

    A grid (``n_axes`` axes × angles every ``angle_step_deg``) scored with distances capped at `SCREEN_CAP` of the
    points' bounding-box diagonal (a near-symmetry moves few points, if any, that far, so its score barely
    changes): every rotation on `PRESCREEN_POINTS` points, the best `PRESCREEN_KEEP` again on 512; then the
    ``n_refine`` best distinct candidates refined (Nelder-Mead) and scored on ``n_query`` points, uncapped.
    """
    points = _check_points(points)
    c = points.mean(axis=0)
    tree = point_tree(points - c)
    R_grid = rotation_grid(min_angle_deg, n_axes, angle_step_deg)
    cap_mm = SCREEN_CAP * float(np.linalg.norm(np.ptp(points, axis=0)))
    res = _grid_screen(points, tree, R_grid, cap_mm)
    best_res, best_R = np.inf, np.eye(3)
    for i in _distinct_minima(R_grid, res, n_refine, 2 * angle_step_deg):
        r, R = _refine_mean(points, tree, R_grid[i], min_angle_deg, n_query)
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


# ------------------------------------------------------------------------ the two-sided residual (spacings)


@dataclass(frozen=True)
class _Sampled:
    """A point set prepared for the search: ``X`` (N,3) mm without duplicates, its tree, ``spacing`` (N,) mm,
    the shape's centre ``c`` (3,) and principal axes ``axes`` (3,3, columns, eigenvalues ``eig`` ascending),
    ``floor`` (the sampling floor, spacings), fixed subsets (indices) for the search, the fits and the checks
    during the search (the final residuals use all points), and the median spacing ``typical`` mm."""

    X: np.ndarray
    tree: KDTree
    spacing: np.ndarray
    c: np.ndarray
    axes: np.ndarray
    eig: np.ndarray
    floor: float
    search: np.ndarray
    fit: np.ndarray
    check: np.ndarray
    typical: float


def _intrinsic_dim(tree: KDTree, X: np.ndarray) -> int:
    """1, 2 or 3: the median over a subset of the number of principal variances of a point's 12 nearest neighbours
    above 5 % of the largest (2 on a surface, 3 in a volume; grid-like vertices give it as well as random
    samples, unlike neighbour-distance ratios)."""
    _, j = nearest(tree, _query_points(X, 2048, seed=3), k=12)
    nb = X[j] - X[j].mean(axis=1, keepdims=True)
    var = np.linalg.eigvalsh(np.einsum("nki,nkj->nij", nb, nb))
    return int(np.clip(np.median((var > 0.05 * var[:, 2:]).sum(axis=1)), 1, 3))


def _prepare(points: np.ndarray) -> _Sampled:
    """Duplicates dropped (an STL lists each vertex once per triangle), spacing, floor, weighted frame."""
    points = _check_points(points)
    _, first = np.unique(points, axis=0, return_index=True)
    X = points[np.sort(first)]
    if len(X) < 2 * SPACING_K:
        raise ValueError(f"model points: {len(X)} distinct points, need at least {2 * SPACING_K}")
    tree = point_tree(X)
    d, j = nearest(tree, X, k=max(SPACING_K, LANDING_K) + 1)
    spacing = d[:, 1 : SPACING_K + 1].mean(axis=1)
    floor = float(np.quantile(d[:, 1] / spacing[j[:, 1 : LANDING_K + 1]].max(axis=1), QUANTILE))
    w = spacing ** _intrinsic_dim(tree, X)
    w = w / w.sum()
    c = w @ X
    eig, axes = np.linalg.eigh(((X - c) * w[:, None]).T @ (X - c))
    subsets = _subset(len(X), _N_SEARCH), _subset(len(X), _N_REFINE), _subset(len(X), _N_CHECK)
    return _Sampled(X, tree, spacing, c, axes, eig, floor, *subsets, float(np.median(spacing)))


def _subset(n_points: int, n: int) -> np.ndarray:
    """Sorted indices of a fixed random subset of n of n_points (all when n_points <= n)."""
    if n_points <= n:
        return np.arange(n_points)
    return np.sort(np.random.default_rng(0).choice(n_points, n, replace=False))


def _moved(S: _Sampled, R: np.ndarray, t: np.ndarray, idx: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """The points (idx, or all) moved by x -> R (x − c) + c + t and by its inverse: (M,3), (M,3) mm."""
    P = S.X if idx is None else S.X[idx]
    return (P - S.c) @ R.T + S.c + t, (P - S.c - t) @ R + S.c


def _landing(S: _Sampled, Y: np.ndarray) -> np.ndarray:
    """(M,) distance of each point of Y (M,3) mm to the set over the spacing where it lands: the largest spacing
    among its LANDING_K nearest points (so that a point landing in a gap of a sparse part next to a dense one is
    measured against the sparse part's spacing)."""
    d, j = nearest(S.tree, Y, k=LANDING_K)
    return d[:, 0] / S.spacing[j].max(axis=1)


def _ratios(S: _Sampled, R: np.ndarray, t: np.ndarray, idx: np.ndarray | None = None) -> np.ndarray:
    """(2,M): `_landing` of each moved point, forward and inverse."""
    return _landing(S, np.vstack(_moved(S, R, t, idx))).reshape(2, -1)


def _fit_translation(S: _Sampled, R: np.ndarray, iters: int = 10) -> np.ndarray:
    """The translation t (3,) mm that best aligns R's moved points with the set (trimmed mean offset, both
    ways, until it moves by less than 1 % of the median spacing): the residual of a rotation is read after it, so
    that the centre's sampling error does not count."""
    t = np.zeros(3)
    for _ in range(iters):
        src, dst = _pairs(S, R, t, S.fit)
        step = (dst - ((src - S.c) @ R.T + S.c + t)).mean(axis=0)
        t = t + step
        if np.linalg.norm(step) < 0.01 * S.typical:
            break
    return t


def _residual(S: _Sampled, R: np.ndarray, t: np.ndarray, idx: np.ndarray | None = None) -> float:
    """Two-sided residual (spacings) of x -> R (x − c) + c + t: the larger QUANTILE of the two directions."""
    return float(np.quantile(_ratios(S, R, t, idx), QUANTILE, axis=1).max())


def symmetry_residual(points: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """Two-sided residual of points (N,3) mm under rotations (K,3,3) about the shape's centre, in local spacings
    (see the module doc): (K,); the identity gives 0, an exact symmetry about the sampling floor
    (`sampling_floor`)."""
    S = _prepare(points)
    rotations = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
    return np.array([_residual(S, R, _fit_translation(S, R)) for R in rotations])


def sampling_floor(points: np.ndarray) -> float:
    """The sampling floor of points (N,3) mm in local spacings: the QUANTILE of each point's distance to its
    nearest other point over that neighbour's spacing."""
    return _prepare(points).floor


# ---------------------------------------------------------------------------------------- fitting elements


def _pairs(S: _Sampled, R: np.ndarray, t: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Point pairs (src, dst) (M,3) with R (src − c) + c + t ≈ dst: nearest neighbours of the subset moved
    forward and backward, the farthest 10 % (in spacings) of each direction dropped."""
    P = S.X[idx]
    fwd, inv = _moved(S, R, t, idx)
    d, j = nearest(S.tree, np.vstack([fwd, inv]), k=1)
    r = (d / S.spacing[j]).reshape(2, -1)
    j = j.reshape(2, -1)
    keep = r <= np.quantile(r, 0.9, axis=1, keepdims=True)
    src = np.vstack([P[keep[0]], S.X[j[1][keep[1]]]])
    dst = np.vstack([S.X[j[0][keep[0]]], P[keep[1]]])
    return src, dst


def _kabsch(src: np.ndarray, dst: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) minimising Σ ‖R (src − c) + c + t − dst‖² over rotations R (3,3) and translations t (3,) mm."""
    a, b = src - c, dst - c
    ma, mb = a.mean(axis=0), b.mean(axis=0)
    U, _, Vt = np.linalg.svd((a - ma).T @ (b - mb))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return R, mb - R @ ma


def _icp(S: _Sampled, R: np.ndarray, iters: int = 30) -> np.ndarray:
    """R (3,3) refined: Kabsch on the nearest-neighbour pairs of both directions, until it moves < 1e-6 rad."""
    t = _fit_translation(S, R, iters=2)
    for _ in range(iters):
        R_new, t = _kabsch(*_pairs(S, R, t, S.fit), S.c)
        step = np.radians(_angle_deg(R_new @ R.T))
        R = R_new
        if step < 1e-6:
            break
    return R


def _polish(S: _Sampled, R: np.ndarray, iters: int = 20) -> np.ndarray:
    """R (3,3) refined further with soft correspondences (EM-ICP): each moved point is paired with the mean of its
    LANDING_K nearest points weighted by exp(−d²/2ℓ²), ℓ the spacing where it lands, both ways, then Kabsch;
    until it moves < 1e-5 rad. Nearest-neighbour ICP stops wherever the pairs stop changing, which on a coarse
    sample is anywhere within a fraction of the spacing; the soft pairs follow a smooth objective, so the fit
    ends nearer the rotation the whole sample supports."""
    P = S.X[S.fit]
    t = _fit_translation(S, R, iters=2)
    for _ in range(iters):
        d, j = nearest(S.tree, np.vstack(_moved(S, R, t, S.fit)), k=LANDING_K)
        w = np.exp(-0.5 * (d / S.spacing[j[:, :1]]) ** 2)
        target = np.einsum("mk,mka->ma", w / w.sum(axis=1, keepdims=True), S.X[j])
        fwd, inv = target[: len(P)], target[len(P) :]
        R_new, t = _kabsch(np.vstack([P, inv]), np.vstack([fwd, P]), S.c)
        step = np.radians(_angle_deg(R_new @ R.T))
        R = R_new
        if step < 1e-5:
            break
    return R


def _snap_angle(R: np.ndarray) -> np.ndarray | None:
    """R with its angle set to the nearest 360°·p/n (n ≤ SNAP_MAX_ORDER) within SNAP_WITHIN_DEG, else None."""
    rv = Rotation.from_matrix(R).as_rotvec()
    angle = np.degrees(np.linalg.norm(rv))
    if angle < 1e-6:
        return None
    exact = np.array([360.0 * p / n for n in range(2, SNAP_MAX_ORDER + 1) for p in range(1, n // 2 + 1)])
    nearest = exact[np.argmin(np.abs(exact - angle))]
    return _rot(rv / np.linalg.norm(rv), float(nearest)) if abs(nearest - angle) <= SNAP_WITHIN_DEG else None


def _passes(S: _Sampled, R: np.ndarray, tol: float) -> tuple[np.ndarray, float] | None:
    """(R, residual) with R's angle snapped if the snapped rotation passes, else R itself if it passes, or None
    (the residual on the check subset; the group's final residuals are read on all points)."""
    for cand in (_snap_angle(R), R):
        if cand is not None:
            r = _residual(S, cand, _fit_translation(S, cand), S.check)
            if r <= tol:
                return cand, r
    return None


def _accept(S: _Sampled, R0: np.ndarray, tol: float, direct: bool = False) -> tuple[np.ndarray, float] | None:
    """(R, residual) of the symmetry near R0 (3,3), or None: refined (`_icp`, then `_polish` if that passes;
    ``direct``: R0 itself tried first), its angle snapped if the snapped rotation passes, verified
    (`_passes`)."""
    if direct and (found := _passes(S, R0, tol)):
        return found
    R = _icp(S, R0)
    if _passes(S, R, tol) is None:
        return None
    return _passes(S, _polish(S, R), tol) or _passes(S, R, tol)


# ----------------------------------------------------------------------------------------------- candidates


def _families(S: _Sampled, min_angle_deg: float) -> list[tuple[np.ndarray, bool]]:
    """One-parameter candidate families (rotations (M,3,3), circular?): for each principal axis, turns about it
    from just under ``min_angle_deg`` to 180° (1° steps), and half-turns about the axes perpendicular to it."""
    out = []
    angles = np.arange(max(min_angle_deg - 2.0, 1.0), 180.0 + 1e-9, 1.0)
    for k in range(3):
        a, u, v = S.axes[:, k], S.axes[:, (k + 1) % 3], S.axes[:, (k + 2) % 3]
        out.append((_rot(a, angles), False))
        phi = np.radians(np.arange(0.0, 180.0, 1.0))
        flips = np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v
        out.append((Rotation.from_rotvec(np.pi * flips).as_matrix(), True))
    return out


def _subset_ratios(S: _Sampled, Rs: np.ndarray, idx: np.ndarray, exact: bool) -> np.ndarray:
    """(M,2,n) forward and inverse ratios of the points idx (n,) under rotations Rs (M,3,3), no translation:
    `_landing` (``exact``) or over the spacing of the nearest point alone (cheaper, larger)."""
    P = S.X[idx] - S.c
    moved = np.concatenate([np.einsum("kab,nb->kna", Rs, P), np.einsum("kba,nb->kna", Rs, P)], axis=1)
    moved = moved.reshape(-1, 3) + S.c
    if exact:
        return _landing(S, moved).reshape(len(Rs), 2, -1)
    d, j = nearest(S.tree, moved, k=1)
    return (d / S.spacing[j]).reshape(len(Rs), 2, -1)


def _coarse(S: _Sampled, Rs: np.ndarray, reject: float) -> np.ndarray:
    """(M,) coarse residual of rotations (M,3,3): `_residual` on the search subset without a translation; those
    whose 90th percentile on a sixteenth of it is over ``reject`` (a symmetry's is about the spacing, an
    asymmetric turn's many), or not among the _N_SCORED lowest of those, are left at that value."""
    first = S.search[:: max(len(S.search) // 32, 1)]
    score = np.quantile(_subset_ratios(S, Rs, first, exact=False), 0.9, axis=2).max(axis=1)
    keep = np.flatnonzero(score <= reject)
    keep = keep[np.argsort(score[keep], kind="stable")[:_N_SCORED]]
    if len(keep):
        score[keep] = np.quantile(_subset_ratios(S, Rs[keep], S.search, exact=True), QUANTILE, axis=2).max(axis=1)
    return score


def _minima(score: np.ndarray, circular: bool, threshold: float, k: int = 4, window: int = 5) -> list[int]:
    """Indices of the (at most k lowest) minima of score (M,) under threshold, each the lowest within ``window``
    samples either side (so that the sampling noise of a flat stretch gives one candidate, not many)."""
    n = len(score)
    offsets = np.arange(-window, window + 1)
    idx = np.arange(n)[:, None] + offsets[None]
    near = score[idx % n] if circular else np.where((idx >= 0) & (idx < n), score[np.clip(idx, 0, n - 1)], np.inf)
    is_min = (score <= near.min(axis=1)) & (score < threshold)
    found = np.flatnonzero(is_min)
    return [int(i) for i in found[np.argsort(score[found], kind="stable")][:k]]


def _continuous(S: _Sampled, axis: np.ndarray, tol: float) -> np.ndarray | None:
    """The refined axis (3,) if turns about it by all of CONTINUOUS_TEST_DEG pass, else None: the axis of the
    quarter-turn about it refined (`_icp`), tested, then polished (`_polish`) if that passes too."""

    def refined_axis(R: np.ndarray) -> np.ndarray | None:
        rv = Rotation.from_matrix(R).as_rotvec()
        return None if np.linalg.norm(rv) < 1e-6 else rv / np.linalg.norm(rv) * np.sign(rv @ axis)

    def passes(a: np.ndarray) -> bool:
        turns = _rot(a, np.array(CONTINUOUS_TEST_DEG))
        return all(_residual(S, R, _fit_translation(S, R), S.check) <= tol for R in turns)

    R = _icp(S, _rot(axis, 90.0))
    a = refined_axis(R)
    if a is None or not passes(a):
        return None
    polished = refined_axis(_polish(S, R))
    return polished if polished is not None and passes(polished) else a


def _grid_candidates(S: _Sampled, min_angle_deg: float, n_axes: int, step_deg: float, thr: float) -> np.ndarray:
    """(M,3,3) distinct low-scoring rotations of a grid over all rotations (for an isotropic inertia)."""
    R_grid = rotation_grid(min_angle_deg, n_axes, step_deg)
    score = _coarse(S, R_grid, 2.0 * thr)
    ok = np.flatnonzero(score < thr)
    return R_grid[ok[_distinct_minima(R_grid[ok], score[ok], 24, 4 * step_deg)]]


# ------------------------------------------------------------------------------------------------ the group


def _nearest(P: np.ndarray, G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For rotations P (M,3,3): the index of the nearest of G (K,3,3) and the angle (deg) to it, (M,), (M,)."""
    cos = (np.einsum("mab,kab->mk", P, G) - 1.0) / 2.0
    k = cos.argmax(axis=1)
    return k, np.degrees(np.arccos(np.clip(cos[np.arange(len(P)), k], -1.0, 1.0)))


def _distinct(Rs: list[np.ndarray]) -> list[int]:
    """Indices of the first of each cluster of rotations within SAME_DEG of each other."""
    keep: list[int] = []
    for i, R in enumerate(Rs):
        if not keep or _nearest(R[None], np.stack([Rs[j] for j in keep]))[1][0] >= SAME_DEG:
            keep.append(i)
    return keep


class _Unbounded(Exception):
    """Verified products of symmetries that pass MAX_ORDER rotations: a continuous symmetry (or loose fits whose
    products drift). ``G`` (G,3,3) the rotations so far."""

    def __init__(self, G: np.ndarray) -> None:
        super().__init__(f"{len(G)} rotations")
        self.G = G


def _close(S: _Sampled, gens: list[np.ndarray], tol: float, unbounded: bool = True) -> np.ndarray | None:
    """The identity, gens and every product of them (G,3,3), each new product verified (`_accept`); None when a
    product fails (then some generator is no symmetry). Past MAX_ORDER: raises `_Unbounded` (``unbounded``), else
    None."""
    G = np.stack([np.eye(3), *gens])
    while True:
        P = np.einsum("iab,jbc->ijac", G, G).reshape(-1, 3, 3)
        new = P[_nearest(P, G)[1] >= SAME_DEG]
        if not len(new):
            return G
        new = new[_distinct(list(new))]
        if len(G) + len(new) > MAX_ORDER:
            if unbounded:
                raise _Unbounded(G)
            return None
        for p in new:
            a = _accept(S, p, tol, direct=True)
            if a is None or _nearest(a[0][None], G)[1][0] < SAME_DEG:
                return None  # no symmetry, or refined onto an element it is not: no group
            G = np.concatenate([G, a[0][None]])


def _project_so3(A: np.ndarray) -> np.ndarray:
    """The rotations (...,3,3) nearest to the matrices A (...,3,3) (polar decomposition)."""
    U, _, Vt = np.linalg.svd(A)
    d = np.sign(np.linalg.det(U @ Vt))
    U[..., :, 2] *= d[..., None]
    return U @ Vt


def _exact_group(G: np.ndarray, iters: int = 12) -> np.ndarray | None:
    """The exact finite group (G,3,3) nearest an approximate one (its products within SAME_DEG of its elements):
    ``g ← proj_SO3(mean_h g(gh) g(h)ᵀ)`` over the multiplication table read off the products, repeated until the
    products are elements to 1e-9°. None when the table is no group's (a row not a permutation)."""
    n = len(G)
    for _ in range(iters):
        P = np.einsum("iab,jbc->ijac", G, G).reshape(-1, 3, 3)
        m, defect = _nearest(P, G)
        m = m.reshape(n, n)
        if any(len(set(row)) != n for row in m):
            return None
        if defect.max() < 1e-9:
            break
        G = _project_so3(np.einsum("ijab,jcb->iac", G[m], G) / n)
        G[0] = np.eye(3)
    return G


def _canonical_order(G: np.ndarray) -> np.ndarray:
    """(G,) the order of G (G,3,3): the identity first, then by angle, then by axis (the angle ≤ 180°)."""
    rv = Rotation.from_matrix(G).as_rotvec()
    angle = np.round(np.degrees(np.linalg.norm(rv, axis=1)), 6)
    axis = np.round(rv / np.maximum(np.linalg.norm(rv, axis=1, keepdims=True), 1e-12), 6)
    return np.lexsort((axis[:, 2], axis[:, 1], axis[:, 0], angle))


def _fit_stats(S: _Sampled, G: np.ndarray) -> tuple[np.ndarray, float]:
    """For the elements G (G,3,3): their two-sided residuals (G,) (`_residual`, all points, translation fitted)
    and the mean squared ratio over all of them, a smooth measure to compare two nearly equal groups."""
    ratios = [_ratios(S, R, _fit_translation(S, R)) for R in G]
    residuals = np.array([np.quantile(r, QUANTILE, axis=1).max() for r in ratios])
    return residuals, float(np.mean([np.mean(r**2) for r in ratios]))


def _principal_turn(S: _Sampled, G: np.ndarray) -> np.ndarray | None:
    """The rotation Q (3,3) that best lays the axes of G's elements (G,3,3, the identity first) that are within
    AXIS_SNAP_DEG of a principal axis onto it (Kabsch; the shortest turn when they are all parallel), or None."""
    rv = Rotation.from_matrix(G[1:]).as_rotvec()
    axes = rv / np.linalg.norm(rv, axis=1, keepdims=True)
    cos = axes @ S.axes
    k = np.abs(cos).argmax(axis=1)
    near = np.flatnonzero(np.abs(cos[np.arange(len(k)), k]) >= np.cos(np.radians(AXIS_SNAP_DEG)))
    if not len(near):
        return None
    src = axes[near]
    dst = S.axes[:, k[near]].T * np.sign(cos[near, k[near]])[:, None]
    if np.linalg.matrix_rank(src, tol=0.1) >= 2:
        return _kabsch(src, dst, np.zeros(3))[0]
    return Rotation.align_vectors(dst[:1], src[:1])[0].as_matrix()


def _snap_axes(S: _Sampled, G: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray] | None:
    """(group, residuals (G,)) of the exact group G (G,3,3), turned onto the principal axes (`_principal_turn`,
    Q G Qᵀ: still exact) if every element still passes and the data fit it no worse; None if G itself fails.
    The principal axes of a random sample deviate from the shape's by about as much as a refined fit does on a
    volume sample, and by much more on a surface sample: the data decide."""
    residuals, fit = _fit_stats(S, G[1:])
    if (residuals > tol).any():
        return None
    Q = _principal_turn(S, G)
    if Q is not None:
        snapped = Q @ G @ Q.T
        snapped_residuals, snapped_fit = _fit_stats(S, snapped[1:])
        if (snapped_residuals <= tol).all() and snapped_fit <= fit:
            G, residuals = snapped, snapped_residuals
    return G, np.concatenate([[0.0], residuals])


def _group(
    S: _Sampled, gens: list[tuple[np.ndarray, float]], tol: float, unbounded: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """(group (G,3,3), residuals (G,)): the exact group generated by the verified elements gens [(R, residual)],
    closed, made exact and laid on the principal axes where the data allow (`_snap_axes`), in canonical order;
    when that fails, the generator with the largest residual is dropped and it is tried again. Raises
    `_Unbounded` for products past MAX_ORDER (``unbounded``; else that is a failure too)."""
    gens = sorted(gens, key=lambda g: g[1])
    Rs = [R for R, _ in gens]
    Rs = [Rs[i] for i in _distinct(Rs)]
    while Rs:
        G = _close(S, Rs, tol, unbounded)
        E = None if G is None else _exact_group(G)
        found = None if E is None else _snap_axes(S, E, tol)
        if found is not None:
            order = _canonical_order(found[0])
            return found[0][order], found[1][order]
        Rs = Rs[:-1]
    return np.eye(3)[None], np.zeros(1)


# ------------------------------------------------------------------------------------------------- results


@dataclass(frozen=True)
class Symmetry:
    """The rotations that map a point set onto itself.

    ``group`` (G,3,3): an exact finite group, the identity first. ``continuous_axis`` (3,) unit or None: every
    turn about it through the centre is a symmetry too; ``group`` then holds the others modulo those turns (the
    identity, and for a cylinder with equal ends a half-turn about a perpendicular axis). ``residuals`` (G,) the
    two-sided residual of each element, ``tol`` the tolerance it passed, ``floor`` the sampling floor (all in
    local spacings, see the module doc)."""

    group: np.ndarray
    continuous_axis: np.ndarray | None
    residuals: np.ndarray
    tol: float
    floor: float

    def metric_group(self, step_deg: float = CONTINUOUS_STEP_DEG) -> np.ndarray:
        """(G',3,3) the finite group for ``rot_error_sym_deg``: ``group``, or with a continuous axis every
        ``group`` element times the turns about the axis by multiples of ``step_deg`` (which must divide 360), so
        the minimum over it is the error modulo turns about the axis, too large by at most ``step_deg / 2``."""
        if self.continuous_axis is None:
            return self.group
        n = round(360.0 / step_deg)
        if n < 1 or abs(n * step_deg - 360.0) > 1e-9:
            raise ValueError(f"step_deg must divide 360°, got {step_deg}")
        turns = _rot(self.continuous_axis, 360.0 * np.arange(n) / n)
        return np.einsum("gab,kbc->gkac", self.group, turns).reshape(-1, 3, 3)

    @property
    def name(self) -> str:
        """Schoenflies name of the rotation group: C1, Cn, Dn, T, O, I, or C∞ / D∞ with a continuous axis."""
        n = len(self.group)
        if self.continuous_axis is not None:
            return "C∞" if n == 1 else "D∞"
        orders = [_order(R, n) for R in self.group]
        m = max(orders)
        if m == n:
            return f"C{n}"
        if n == 2 * m:
            return f"D{m}"
        return {(12, 3): "T", (24, 4): "O", (60, 5): "I"}.get((n, m), f"order {n}")

    def describe(self) -> str:
        """e.g. ``C1 (identity)``, ``D2 (4 rotations)``, ``C∞ about (+0.00, +0.00, +1.00)``."""
        if self.continuous_axis is not None:
            a = self.continuous_axis
            return f"{self.name} about ({a[0]:+.2f}, {a[1]:+.2f}, {a[2]:+.2f})"
        n = len(self.group)
        return f"{self.name} ({'identity' if n == 1 else f'{n} rotations'})"


def _order(R: np.ndarray, n_max: int) -> int:
    """The smallest k ≥ 1 with R^k = I (to 1e-6 rad), at most n_max."""
    P = R.copy()
    for k in range(1, n_max + 1):
        if np.abs(P - np.eye(3)).max() < 1e-6:
            return k
        P = P @ R
    return n_max


def _with_axis(S: _Sampled, axis: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """(group, residuals) modulo turns about a continuous axis: the identity, and the half-turn about an axis
    perpendicular to it if that passes (all such half-turns are one modulo the turns)."""
    e = S.axes[:, np.argmin(np.abs(S.axes.T @ axis))]
    n = np.cross(axis, e)
    F = _rot(n / np.linalg.norm(n), 180.0)
    r = _residual(S, F, _fit_translation(S, F))
    return (np.stack([np.eye(3), F]), np.array([0.0, r])) if r <= tol else (np.eye(3)[None], np.zeros(1))


def _find_continuous(S: _Sampled, families: list, scores: list, thr: float, tol: float) -> np.ndarray | None:
    """The continuous axis (3,) among the principal axes whose turn family scores under thr almost everywhere
    (see `_continuous`), or None; ValueError for more than one (every rotation is a symmetry)."""
    found = [
        a
        for k in range(3)
        if (scores[2 * k] < thr).mean() >= 0.9 and (a := _continuous(S, S.axes[:, k], tol)) is not None
    ]
    if len(found) > 1:
        raise ValueError("model points are symmetric under turns about two axes (a sphere?): no finite group")
    return found[0] if found else None


def _span(Rs: list[np.ndarray]) -> np.ndarray:
    """(G,3,3) the identity, Rs and their products (one per SAME_DEG), at most MAX_ORDER: what the closure of Rs
    will hold if they are symmetries (matrices only, nothing verified)."""
    G = np.stack([np.eye(3), *Rs])
    G = G[_distinct(list(G))]
    while len(G) <= MAX_ORDER:
        P = np.einsum("iab,jbc->ijac", G, G).reshape(-1, 3, 3)
        new = P[_nearest(P, G)[1] >= SAME_DEG]
        if not len(new):
            break
        G = np.concatenate([G, new[_distinct(list(new))]])
    return G


def _verified(
    S: _Sampled, candidates: list[np.ndarray], tol: float, min_angle_deg: float, skip_deg: float = SAME_DEG
) -> list:
    """[(R, residual)]: the candidates (best first) that refine into a passing element of at least
    ``min_angle_deg``, skipping those within ``skip_deg`` (about their own spacing) of one already tried or of a
    product of those found (the closure verifies those: refining each would cost as much again)."""
    tried: list[np.ndarray] = []
    found = []
    span = np.eye(3)[None]
    for R in candidates:
        near = np.concatenate([span, np.stack(tried)]) if tried else span
        if _nearest(R[None], near)[1][0] < skip_deg:
            continue
        tried.append(R)
        a = _accept(S, R, tol)
        if a is not None and _angle_deg(a[0]) >= min_angle_deg - SAME_DEG:
            found.append(a)
            span = _span([R for R, _ in found])
    return found


def _continuous_among(S: _Sampled, rotations: np.ndarray, tol: float, max_axes: int = 6) -> np.ndarray | None:
    """The continuous axis among the axes of rotations (M,3,3) other than half-turns (`_continuous` on one axis
    per cluster, the first ``max_axes`` clusters), or None; ValueError for more than one."""
    rv = Rotation.from_matrix(rotations.reshape(-1, 3, 3)).as_rotvec()
    angle = np.degrees(np.linalg.norm(rv, axis=1))
    clusters: list[np.ndarray] = []
    for v in rv[(angle > SAME_DEG) & (angle < 180.0 - SAME_DEG)]:
        a = v / np.linalg.norm(v)
        if all(abs(a @ b) < np.cos(np.radians(SAME_DEG)) for b in clusters):
            clusters.append(a)
    continuous = []
    clusters = clusters[:max_axes]
    for a in clusters:
        axis = _continuous(S, a, tol)
        if axis is not None:
            continuous.append(axis)
        if len(continuous) > 1:
            raise ValueError("model points are symmetric under turns about two axes (a sphere?): no finite group")
    return continuous[0] if continuous else None


def _search(
    S: _Sampled, tol: float, min_angle_deg: float, n_axes: int, step_deg: float
) -> tuple[list, np.ndarray | None]:
    """([(R, residual)] verified elements, continuous axis or None): the candidate families (or, for an isotropic
    inertia, the grid, whose turns' axes are then tested for a continuous symmetry) scored, refined, verified."""
    thr = COARSE_FACTOR * tol
    if (S.eig[2] - S.eig[0]) / S.eig[2] < ISOTROPIC_SPREAD:
        grid = _grid_candidates(S, min_angle_deg, n_axes, step_deg, thr)
        axis = _continuous_among(S, grid, tol)
        if axis is not None:
            return [], axis
        return _verified(S, list(grid), tol, min_angle_deg, max(SAME_DEG, 2.0 * step_deg)), None
    families = _families(S, min_angle_deg)
    scores = [_coarse(S, Rs, 2.0 * thr) for Rs, _ in families]
    axis = _find_continuous(S, families, scores, thr, tol)
    if axis is not None:
        return [], axis
    candidates = [
        (sc[i], Rs[i]) for (Rs, circ), sc in zip(families, scores, strict=True) for i in _minima(sc, circ, thr)
    ]
    return _verified(S, [R for _, R in sorted(candidates, key=lambda c: c[0])], tol, min_angle_deg), None


def find_symmetry(
    points: np.ndarray,
    tol: float | None = None,
    min_angle_deg: float = 30.0,
    n_axes: int = 400,
    angle_step_deg: float = 5.0,
) -> Symmetry:
    """The symmetries of points (N,3) mm (see the module doc): the turns of at least ``min_angle_deg`` (and their
    products) whose two-sided residual is at most ``tol`` local spacings (default ``TOL_FACTOR`` × the sampling
    floor). ``n_axes`` and ``angle_step_deg`` set the grid searched when the inertia is isotropic. Raises
    ValueError for points symmetric under turns about more than one axis (a sphere)."""
    S = _prepare(points)
    tol = TOL_FACTOR * S.floor if tol is None else float(tol)
    found, axis = _search(S, tol, min_angle_deg, n_axes, angle_step_deg)
    if axis is None:
        try:
            G, residuals = _group(S, found, tol)
            return Symmetry(G, None, residuals, tol, S.floor)
        except _Unbounded as unbounded:  # a continuous axis, or loosely fitted elements whose products drift
            axis = _continuous_among(S, unbounded.G, tol)
            if axis is None:
                G, residuals = _group(S, found, tol, unbounded=False)
                return Symmetry(G, None, residuals, tol, S.floor)
    group, residuals = _with_axis(S, axis, tol)
    return Symmetry(group, axis, residuals, tol, S.floor)


def symmetry_group(
    points: np.ndarray,
    tol: float | None = None,
    min_angle_deg: float = 30.0,
    n_axes: int = 400,
    angle_step_deg: float = 5.0,
    continuous_step_deg: float = CONTINUOUS_STEP_DEG,
) -> np.ndarray:
    """(G,3,3) the finite group of rotations about the shape's centre that map points (N,3) mm onto themselves,
    the identity first (the identity alone for an asymmetric model): `find_symmetry`'s ``metric_group``, so a
    continuous axis comes as turns about it every ``continuous_step_deg``."""
    return find_symmetry(points, tol, min_angle_deg, n_axes, angle_step_deg).metric_group(continuous_step_deg)
