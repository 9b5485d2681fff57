"""Self-similarity and symmetry groups of model points (pico_dist.geometry.symmetry), the procedural joints'
asymmetry, and the synthetic pose priors (pico_dist.synth.poses)."""

from __future__ import annotations

import functools
import time

import numpy as np
import pytest
import trimesh
from helpers import random_rotations, rot_z
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pico_dist.constants import official_K
from pico_dist.data.model_symmetry import model_symmetry, model_symmetry_group
from pico_dist.geometry.symmetry import (
    find_symmetry,
    nn_residual_mm,
    rotation_grid,
    sampling_floor_mm,
    self_similarity,
    symmetry_group,
    symmetry_residual,
)
from pico_dist.metrics import rot_error_sym_deg
from pico_dist.synth.generator import frame_rng
from pico_dist.synth.instrument import build_instrument
from pico_dist.synth.poses import (
    SURGRIPE_CONE_DEG,
    SURGRIPE_ENTRY,
    SURGRIPE_ROLL_DEG,
    SURGRIPE_WRIST_DEG,
    SURGRIPE_Z_MM,
    PoseRejected,
    sample_pose,
)

#: The box of issue 15: ±6 × ±3 × ±2 mm.
BOX_HALF_MM = (6.0, 3.0, 2.0)
#: A box's rotations onto itself: the identity and the half-turns about x, y and z (the group D2).
D2 = np.stack([np.eye(3)] + [np.diag(d) for d in ([1.0, -1, -1], [-1.0, 1, -1], [-1.0, -1, 1])])


def box_surface(n: int, extents_mm=(12.0, 6.0, 3.0), seed: int = 0) -> np.ndarray:
    """(n,3) points on the surface of a box centred at the origin, area-weighted: symmetric under the identity
    and the 180° turns about x, y and z (its extents differ, so nothing else)."""
    rng = np.random.default_rng(seed)
    e = np.asarray(extents_mm, dtype=np.float64) / 2
    areas = np.array([e[1] * e[2], e[0] * e[2], e[0] * e[1]])
    axis = rng.choice(3, size=n, p=areas / areas.sum())
    pts = rng.uniform(-1.0, 1.0, size=(n, 3)) * e
    pts[np.arange(n), axis] = rng.choice([-1.0, 1.0], size=n) * e[axis]
    return pts


def box_volume(n: int = 4000, seed: int = 0) -> np.ndarray:
    """(n,3) points uniform in the box of issue 15 (±6 × ±3 × ±2 mm)."""
    return np.random.default_rng(seed).uniform(-1.0, 1.0, size=(n, 3)) * BOX_HALF_MM


def lugged_box(centred: bool, seed: int = 0) -> np.ndarray:
    """Issue 15's lugged box: `box_volume` (4,000 points) with a lug of 1,500 points on its +x side (x from 6 to
    9 mm), 27 % of the points. ``centred``: the lug spans y ±1.5, z ±1 mm, so the half-turn about x still maps
    the shape onto itself, and nothing else does (the half-turns about y and z move the lug to the -x side, other
    turns about x tip the 6 × 4 mm cross-section); else it spans y 0.5..2.5, z 0..1.5 mm and only the identity
    does."""
    lo, hi = ([6.0, -1.5, -1.0], [9.0, 1.5, 1.0]) if centred else ([6.0, 0.5, 0.0], [9.0, 2.5, 1.5])
    lug = np.random.default_rng(seed + 100).uniform(lo, hi, size=(1500, 3))
    return np.vstack([box_volume(4000, seed), lug])


def knobbed_box(n: int, seed: int = 0) -> np.ndarray:
    """The box of `box_surface` with a knob on one corner of its +x face: no symmetry but the identity."""
    rng = np.random.default_rng(seed + 1)
    knob = rng.uniform(-0.5, 0.5, size=(n // 6, 3)) * [2.0, 2.0, 2.0] + [7.0, 2.0, 1.0]
    return np.vstack([box_surface(n - len(knob), seed=seed), knob])


def cylinder(n: int, volume: bool, seed: int = 0) -> np.ndarray:
    """(n,3) points in (``volume``) or on the surface of a cylinder of radius 2 mm and length 10 mm about z."""
    rng = np.random.default_rng(seed)
    phi = rng.uniform(0.0, 2 * np.pi, n)
    z = rng.uniform(-5.0, 5.0, n)
    if volume:
        r = 2.0 * np.sqrt(rng.uniform(0.0, 1.0, n))
    else:  # the side (area 40π mm²) or one of the caps (4π each), area-weighted
        part = rng.choice(3, size=n, p=np.array([40.0, 4.0, 4.0]) / 48.0)
        r = np.where(part == 0, 2.0, 2.0 * np.sqrt(rng.uniform(0.0, 1.0, n)))
        z = np.select([part == 1, part == 2], [5.0, -5.0], z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def d2_symmetric_box(n: int = 1000, seed: int = 0) -> np.ndarray:
    """(4n,3): n points in the box of issue 15 and their images under the three half-turns, an exactly
    D2-symmetric set."""
    p = box_volume(n, seed)
    return np.vstack([p @ S.T for S in D2])


def angles_deg(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(len A, len B) geodesic angles (degrees) between rotations A (M,3,3) and B (K,3,3)."""
    cos = (np.einsum("iab,jab->ij", A, B) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def same_rotations(A: np.ndarray, B: np.ndarray, tol_deg: float) -> bool:
    """A (M,3,3) and B (K,3,3) hold the same rotations: M == K and each within tol_deg of one of the other."""
    d = angles_deg(A, B)
    return len(A) == len(B) and bool((d.min(axis=1) < tol_deg).all() and (d.min(axis=0) < tol_deg).all())


def assert_exact_group(G: np.ndarray) -> None:
    """G (G,3,3): rotations, the identity first, every product and inverse an element (to 1e-9), none twice."""
    np.testing.assert_allclose(G[0], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(G @ np.swapaxes(G, 1, 2), np.broadcast_to(np.eye(3), G.shape), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(G), 1.0, atol=1e-9)
    for P in (np.einsum("iab,jbc->ijac", G, G).reshape(-1, 3, 3), np.swapaxes(G, 1, 2)):
        nearest = G[angles_deg(P, G).argmin(axis=1)]
        np.testing.assert_allclose(P, nearest, atol=1e-9)
    assert angles_deg(G, G)[~np.eye(len(G), dtype=bool)].min(initial=360.0) > 1.0  # no element twice


# ------------------------------------------------------------------------------ the mean residual (mm)


def test_residual_of_identity_is_zero_and_of_a_turn_is_positive() -> None:
    pts = knobbed_box(6000)
    res = nn_residual_mm(pts, np.stack([np.eye(3), rot_z(90.0)]))
    assert res[0] == 0.0 and res[1] > 0.5


def test_a_capped_residual_is_exact_under_the_cap_and_at_most_the_cap_beyond_it() -> None:
    """The screen of `self_similarity`: a turn that moves no point beyond the cap scores its exact residual, one
    that moves points farther scores less, but never more than the cap."""
    pts = knobbed_box(6000)
    R = np.stack([rot_z(2.0), rot_z(90.0), rot_z(180.0)])
    exact = nn_residual_mm(pts, R)
    near_cap = 10.0 * exact[0]  # far above the small turn's residual
    capped = nn_residual_mm(pts, R, cap_mm=near_cap)
    assert capped[0] == pytest.approx(exact[0], rel=1e-12)
    assert np.all(capped <= exact + 1e-12) and np.all(capped <= near_cap)
    tight = nn_residual_mm(pts, R, cap_mm=exact[1] / 4)  # the quarter turn moves many points farther than this
    assert tight[1] < exact[1] and tight[1] <= exact[1] / 4


def test_rotation_grid_holds_only_rotations_of_at_least_the_minimum_angle() -> None:
    R = rotation_grid(30.0, n_axes=50, angle_step_deg=10.0)
    angles = np.degrees(np.linalg.norm(Rotation.from_matrix(R).as_rotvec(), axis=1))
    assert angles.min() == pytest.approx(30.0, abs=1e-6) and angles.max() == pytest.approx(180.0, abs=1e-6)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)


def test_self_similarity_finds_the_half_turn_of_a_box_and_not_of_a_knobbed_one() -> None:
    box = self_similarity(box_surface(6000), n_axes=200, angle_step_deg=6.0)
    assert box.angle_deg == pytest.approx(180.0, abs=1.0)
    assert box.residual_mm < 2 * box.floor_mm
    knob = self_similarity(knobbed_box(6000), n_axes=200, angle_step_deg=6.0)
    assert knob.residual_mm > 3 * knob.floor_mm


@pytest.mark.parametrize("shape", ["box", "knobbed"])
def test_the_two_step_screen_picks_the_candidates_of_the_whole_512_point_screen(shape: str) -> None:
    """`self_similarity`'s grid screen scores only the best 5 % of a 128-point pre-screen on 512 points: the
    distinct candidates it hands to the refinement are those of scoring the whole grid on 512 points."""
    from pico_dist.geometry.nearest import point_tree
    from pico_dist.geometry.symmetry import SCREEN_CAP, _distinct_minima, _grid_screen

    pts = (box_surface if shape == "box" else knobbed_box)(6000)
    c = pts.mean(axis=0)
    tree = point_tree(pts - c)
    R = rotation_grid(30.0, n_axes=80, angle_step_deg=6.0)
    cap = SCREEN_CAP * float(np.linalg.norm(np.ptp(pts, axis=0)))
    whole = nn_residual_mm(pts, R, n_query=512, tree=tree, cap_mm=cap)
    assert _distinct_minima(R, _grid_screen(pts, tree, R, cap), 6, 12.0) == _distinct_minima(R, whole, 6, 12.0)


def test_self_similarity_is_invariant_to_a_rigid_motion_of_the_points() -> None:
    pts = knobbed_box(8000)
    R = random_rotations(3)[0]
    a = self_similarity(pts, n_axes=150, angle_step_deg=8.0)
    b = self_similarity(pts @ R.T + [5.0, -3.0, 40.0], n_axes=150, angle_step_deg=8.0)
    assert b.residual_mm == pytest.approx(a.residual_mm, rel=0.15)


# --------------------------------------------------------------------- the two-sided residual and the group


def test_two_sided_residual_sees_a_lug_the_mean_residual_dilutes() -> None:
    """Issue 15: the half-turn about z moves the lug (27 % of the points) off the shape. Its mean residual is
    less than twice the plain box's (where that turn is a symmetry); its two-sided residual over twice the
    tolerance, the box's under it."""
    lugged, box = lugged_box(centred=True), box_volume()
    Rz = D2[3:4]
    assert nn_residual_mm(lugged, Rz)[0] < 2 * nn_residual_mm(box, Rz)[0]
    assert symmetry_residual(lugged, Rz)[0] > 2 * find_symmetry(lugged).tol
    assert symmetry_residual(box, Rz)[0] < find_symmetry(box).tol
    assert symmetry_residual(lugged, np.eye(3)[None])[0] < 1e-9


def test_symmetry_group_of_a_box_is_its_four_half_turns() -> None:
    pts = box_surface(6000)
    G = symmetry_group(pts, n_axes=200, angle_step_deg=6.0)
    assert len(G) == 4
    np.testing.assert_allclose(G[0], np.eye(3))
    assert same_rotations(G, D2, 1.0)  # each half-turn found, to within a degree
    # and each maps the points onto themselves as well as the sampling allows
    assert nn_residual_mm(pts, G).max() < 2 * sampling_floor_mm(pts)


@pytest.mark.parametrize("sampling, max_error_deg", [("volume", 1.5), ("surface", 0.3)])
def test_the_issue_box_is_d2_sampled_in_its_volume_or_on_its_surface(sampling: str, max_error_deg: float) -> None:
    """The same box (±6 × ±3 × ±2 mm) gives the same group however it is sampled, and a pose turned exactly 180°
    about one of its axes gets a symmetry-aware error under 1.5° (the issue: 2.7°; over 8 samples of 4,000 points in
    its volume 0.2-1.3°, mean 0.6°; 6,000 on its surface under 0.15°). No less: a random sample is itself symmetric
    only to within its sampling."""
    pts = box_volume(4000) if sampling == "volume" else box_surface(6000, extents_mm=(12.0, 6.0, 4.0))
    s = find_symmetry(pts)
    assert s.name == "D2" and s.continuous_axis is None
    assert same_rotations(s.group, D2, max_error_deg)
    assert_exact_group(s.group)
    R_gt = random_rotations(4, 5)
    for turn in D2[1:]:
        assert rot_error_sym_deg(R_gt @ turn, R_gt, s.group).max() < max_error_deg


def test_an_exactly_symmetric_sample_gives_exact_elements() -> None:
    """Where the data allow it (a sample that is exactly D2-symmetric, anywhere and turned any way), the elements
    are exact: a pose turned exactly 180° gets a symmetry-aware error under 0.01°."""
    Q = random_rotations(11)[0]
    pts = d2_symmetric_box() @ Q.T + [3.0, -2.0, 7.0]
    s = find_symmetry(pts)
    expected = Q @ D2 @ Q.T
    assert same_rotations(s.group, expected, 1e-4)
    R_gt = random_rotations(12, 5)
    for turn in expected[1:]:
        assert rot_error_sym_deg(R_gt @ turn, R_gt, s.group).max() < 0.01


@pytest.mark.parametrize("centred", [True, False])
def test_lugged_box_keeps_only_the_turns_that_map_it_onto_itself(centred: bool) -> None:
    """Issue 15's lugged box: no turn of ~30° about the long axis, no half-turn that moves the lug; exactly the
    rotations that map it onto itself (see `lugged_box`): the half-turn about x for a centred lug, else none."""
    s = find_symmetry(lugged_box(centred))
    expected = D2[:2] if centred else D2[:1]
    assert same_rotations(s.group, expected, 2.0), Rotation.from_matrix(s.group).as_rotvec(degrees=True)
    assert_exact_group(s.group)


@pytest.mark.parametrize(
    "points, name",
    [
        (lambda: box_volume(4000), "D2"),
        (lambda: lugged_box(True), "C2"),
        (lambda: knobbed_box(6000), "C1"),
        (lambda: np.asarray(trimesh.sample.sample_surface(trimesh.creation.box((4, 4, 12)), 5000, seed=1)[0]), "D4"),
        (
            lambda: np.asarray(
                trimesh.sample.sample_surface(trimesh.creation.cylinder(3, 8, sections=6), 6000, seed=2)[0]
            ),
            "D6",
        ),
    ],
    ids=["box", "lugged", "knobbed", "square-prism", "hexagonal-prism"],
)
def test_the_group_is_closed_under_composition(points, name: str) -> None:
    """Whatever the shape, the result is a finite group: closed under products and inverses, exactly."""
    s = find_symmetry(points())
    assert s.name == name
    assert_exact_group(s.group)
    assert (s.residuals <= s.tol).all()


@pytest.mark.parametrize("volume", [False, True], ids=["surface", "volume"])
def test_a_cylinder_has_a_continuous_axis(volume: bool) -> None:
    """A cylinder: every turn about its axis and a half-turn about a perpendicular one (D∞). The metric group
    measures the error modulo turns about the axis (to within half its 2° step), and no more."""
    s = find_symmetry(cylinder(6000, volume))
    assert s.name == "D∞"
    assert abs(s.continuous_axis[2]) > np.cos(np.radians(0.5))
    assert abs(Rotation.from_matrix(s.group[1]).as_rotvec() @ s.continuous_axis) < 1e-9  # the flip is ⟂
    G = s.metric_group()
    assert len(G) == 360
    assert_exact_group(G)
    R_gt = random_rotations(21, 4)
    spun = Rotation.from_euler("z", 37.3, degrees=True).as_matrix()
    assert rot_error_sym_deg(R_gt @ spun, R_gt, G).max() < 1.0 + 0.5
    tipped = Rotation.from_euler("x", 10.0, degrees=True).as_matrix()
    np.testing.assert_allclose(rot_error_sym_deg(R_gt @ tipped, R_gt, G), 10.0, atol=0.5)
    with pytest.raises(ValueError, match="divide"):
        s.metric_group(7.0)


def test_a_sphere_has_no_finite_group() -> None:
    v = np.random.default_rng(0).normal(size=(3000, 3))
    with pytest.raises(ValueError, match="two axes"):
        find_symmetry(3.0 * v / np.linalg.norm(v, axis=1, keepdims=True))


def test_uneven_density_gives_the_group_of_even_sampling() -> None:
    """A box whose +x half is sampled 10× denser, and the vertices of a box mesh subdivided once more on its +x
    half (as STL vertices are denser where the mesh is finer), give the group of the evenly sampled box."""
    even = find_symmetry(box_surface(6000, extents_mm=(12.0, 6.0, 4.0)))
    dense = box_surface(40000, extents_mm=(12.0, 6.0, 4.0), seed=3)
    rng = np.random.default_rng(4)
    half = dense[(dense[:, 0] > 0) | (rng.uniform(size=len(dense)) < 0.1)][:8000]
    mesh = trimesh.creation.box((12.0, 6.0, 4.0)).subdivide().subdivide().subdivide()
    mesh = mesh.subdivide(face_index=np.flatnonzero(mesh.triangles_center[:, 0] > 0))
    vertices = np.vstack([mesh.vertices, mesh.vertices[:100]])  # an STL lists vertices more than once
    for pts in (half, vertices):
        s = find_symmetry(pts)
        assert s.name == even.name == "D2"
        assert same_rotations(s.group, even.group, 1.0)


@pytest.mark.parametrize("tool", ["LND", "MBF"])
def test_procedural_joint_is_not_self_similar(tool: str) -> None:
    """Issue 7: the smallest residual over rotations of at least 30° is at least 0.25 mm (2 px at 100 mm); and
    the joint's symmetry group is the identity alone, found in seconds."""
    points = build_instrument(tool).joint_points
    s = self_similarity(points)
    print(f"\n{tool}: self-similarity {s.residual_mm:.3f} mm at {s.angle_deg:.0f}° about {np.round(s.axis, 2)}")
    assert s.residual_mm >= 0.25
    t0 = time.perf_counter()
    sym = find_symmetry(points)
    print(f"{tool}: symmetry group {sym.describe()} in {time.perf_counter() - t0:.2f} s")
    assert sym.name == "C1" and len(symmetry_group(points)) == 1


@functools.cache
def _box_and_group() -> tuple[np.ndarray, np.ndarray]:
    pts = box_surface(3000, extents_mm=(12.0, 6.0, 4.0))
    return pts, find_symmetry(pts).group


@settings(max_examples=6)
@given(st.integers(0, 2**31 - 1))
def test_the_group_turns_with_the_points(seed: int) -> None:
    """For a random rotation Q (and shift), the group of the turned points is Q G Qᵀ."""
    pts, G = _box_and_group()
    Q = random_rotations(seed)[0]
    turned = find_symmetry(pts @ Q.T + [10.0, -4.0, 2.5]).group
    assert same_rotations(turned, Q @ G @ Q.T, 0.5)


def test_symmetry_is_cached_on_disk(tmp_path) -> None:
    pts = cylinder(3000, volume=False)
    first = model_symmetry(pts, cache_dir=tmp_path)
    assert len(list(tmp_path.glob("symmetry-*.npy"))) == 1
    again = model_symmetry(pts, cache_dir=tmp_path)
    np.testing.assert_array_equal(again.group, first.group)
    np.testing.assert_array_equal(again.continuous_axis, first.continuous_axis)
    assert again.describe() == first.describe() and again.tol == first.tol
    assert model_symmetry_group(pts, cache_dir=tmp_path).shape == (360, 3, 3)
    path = next(tmp_path.glob("symmetry-*.npy"))
    np.save(path, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="not a symmetry"):
        model_symmetry(pts, cache_dir=tmp_path)


def _prior_samples(prior: str, tool: str, n: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    inst, K = build_instrument(tool), official_K(tool)
    rng = frame_rng(0, tool, "TRAIN", 7)
    out = []
    while len(out) < n:
        try:
            out.append(sample_pose(rng, K, inst, prior))
        except PoseRejected:
            continue
    return out


@pytest.mark.parametrize("tool", ["LND", "MBF"])
def test_surgripe_prior_keeps_to_its_ranges(tool: str) -> None:
    entry = np.asarray(SURGRIPE_ENTRY[tool]) / np.linalg.norm(SURGRIPE_ENTRY[tool])
    for R, t, R_shaft in _prior_samples("surgripe", tool, 60):
        assert SURGRIPE_Z_MM[0] <= t[2] <= SURGRIPE_Z_MM[1]
        prox = -R_shaft[:, 2]
        assert np.degrees(np.arccos(np.clip(prox @ entry, -1, 1))) <= SURGRIPE_CONE_DEG + 1e-6
        roll, pitch, yaw = np.degrees(Rotation.from_matrix(R_shaft.T @ R).as_euler("ZXY"))
        assert abs(roll) <= SURGRIPE_ROLL_DEG + 1e-6  # so the 180° twin (roll ± 180°) never occurs
        assert abs(pitch) <= SURGRIPE_WRIST_DEG + 1e-6 and abs(yaw) <= SURGRIPE_WRIST_DEG + 1e-6


def test_wide_prior_spans_any_roll_and_surgripe_is_narrower() -> None:
    def rolls(prior: str) -> np.ndarray:
        samples = _prior_samples(prior, "LND", 80)
        return np.array([Rotation.from_matrix(Rs.T @ R).as_euler("ZXY", degrees=True)[0] for R, _, Rs in samples])

    def spread_deg(prior: str) -> float:  # mean angle to the chordal mean rotation: the mean-pose baseline
        R = np.stack([s[0] for s in _prior_samples(prior, "LND", 80)])
        mean = Rotation.from_matrix(R).mean()
        return float(np.degrees((Rotation.from_matrix(R) * mean.inv()).magnitude()).mean())

    wide = rolls("wide")
    assert (np.abs(wide) > 120).any() and (np.abs(wide) < 60).any()
    assert spread_deg("surgripe") < 0.6 * spread_deg("wide")


def test_unknown_prior_is_an_error() -> None:
    with pytest.raises(ValueError, match="pose prior"):
        sample_pose(np.random.default_rng(0), official_K("LND"), build_instrument("LND"), "narrow")
