"""Official pose metrics (docs/design/metrics.md): hand-computed cases, threshold edges, properties, input checks."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest
from helpers import random_rotations, rot_z
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pico_dist.geometry.so3 import orthonormality_error
from pico_dist.metrics import (
    PER_FRAME_KEYS,
    add_distance_mm,
    add_pass,
    adds_distance_mm,
    cmd_pass,
    pose_metrics,
    proj2d_distance_px,
    proj2d_pass,
    rot_error_deg,
    rot_error_sym_deg,
    spearman,
    trans_error_mm,
    xy_error_mm,
    z_error_mm,
)
from pico_dist.metrics.pose import _adds_distance_mm_reference, _model_tree, average_ranks

K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
# Integer-valued model so translation-only offsets give bit-exact distances.
CUBE = np.array([[x, y, z] for x in (-4.0, 4.0) for y in (-2.0, 2.0) for z in (-1.0, 1.0)])
FOUR = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 10.0, 0.0], [0.0, 0.0, 10.0]])


def pose(R=None, t=(0.0, 0.0, 100.0)) -> np.ndarray:
    R = np.eye(3) if R is None else np.asarray(R, dtype=np.float64)
    return np.concatenate([R, np.asarray(t, dtype=np.float64)[:, None]], axis=1)


def batch(*poses) -> np.ndarray:
    return np.stack(poses)


# ---------------------------------------------------------------------------------------------------- hand cases


def test_translation_only_offset_5mm():
    gt = pose(rot_z(30), (1.0, 2.0, 100.0))
    pred = pose(rot_z(30), (1.0, 2.0 + 3.0, 100.0 + 4.0))  # (0,3,4) offset: 5 mm
    m = pose_metrics(pred[None], gt[None], CUBE, diameter_mm=100.0, K=K)
    assert m.trans_error_mm == pytest.approx(5.0)
    assert m.rot_error_deg == pytest.approx(0.0, abs=1e-6)
    assert m.add_mean_mm == pytest.approx(5.0)
    assert m.per_frame["add_mm"][0] == pytest.approx(5.0)
    assert m.adds_mean_mm <= m.add_mean_mm + 1e-12
    assert m.xy_error_mm == pytest.approx(3.0)
    assert m.z_error_mm == pytest.approx(4.0)
    assert m.n_frames == 1


@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_rotation_90_and_180(axis):
    R_gt = Rotation.from_euler("zyx", [10, 20, 30], degrees=True).as_matrix()
    for deg in (90.0, 180.0):
        R_pred = Rotation.from_euler(axis, deg, degrees=True).as_matrix() @ R_gt
        # arccos is ill-conditioned at -1: near 180° float64 rounding gives ~1e-6° (inherent to the formula)
        assert rot_error_deg(R_pred, R_gt) == pytest.approx(deg, abs=1e-5)
        assert rot_error_deg(R_gt, R_pred) == pytest.approx(deg, abs=1e-5)


def test_identity_rotation_is_exactly_zero_without_nan():
    Rs = Rotation.random(200, random_state=1).as_matrix()
    err = rot_error_deg(Rs, Rs)
    assert np.all(np.isfinite(err))
    assert np.all(err < 1e-5)
    assert rot_error_deg(np.eye(3), np.eye(3)) == 0.0
    # a trace slightly above 3 from rounding is clipped, not NaN
    assert rot_error_deg(np.eye(3) * (1 + 1e-12), np.eye(3)) == 0.0


def test_add_hand_computed_four_points():
    # Rz(90): (10,0,0)->(0,10,0) and (0,10,0)->(-10,0,0) move 10√2 each; origin and (0,0,10) stay.
    R_p, R_g, t = rot_z(90), np.eye(3), np.array([0.0, 0.0, 50.0])
    assert add_distance_mm(R_p, t, R_g, t, FOUR) == pytest.approx(10 * math.sqrt(2) * 2 / 4)
    # ADD-S: gt (10,0,0) nearest predicted point is the origin (10 mm); the other three coincide with a pred point.
    assert adds_distance_mm(R_p, t, R_g, t, FOUR) == pytest.approx(10.0 / 4)
    # Adding a 2 mm x-offset to the prediction: distances by hand.
    t_p = t + np.array([2.0, 0.0, 0.0])
    moved = FOUR @ R_p.T + np.array([2.0, 0.0, 0.0])
    by_hand = np.mean([math.dist(a, b) for a, b in zip(moved, FOUR, strict=True)])
    assert add_distance_mm(R_p[None], t_p[None], R_g[None], t[None], FOUR) == pytest.approx([by_hand])


def test_symmetric_model_adds_zero_add_not():
    half = np.array([[5.0, 1.0, 0.0], [3.0, -2.0, 1.0], [1.0, 4.0, -2.0], [-2.0, 6.0, 3.0]])
    sym = np.concatenate([half, half * [-1.0, -1.0, 1.0]])  # invariant under Rz(180)
    R_gt = Rotation.from_euler("xyz", [20, -35, 50], degrees=True).as_matrix()
    t = np.array([5.0, -3.0, 120.0])
    gt = pose(R_gt, t)
    pred = pose(R_gt @ rot_z(180), t)
    m = pose_metrics(pred[None], gt[None], sym, diameter_mm=15.0, K=K)
    assert m.adds_mean_mm == pytest.approx(0.0, abs=1e-9)
    assert m.add_mean_mm > 1.0
    assert m.adds_10 == 1.0 and m.add_10 == 0.0
    assert m.rot_error_deg == pytest.approx(180.0)


def test_pure_z_offset_decomposition():
    gt = pose(rot_z(45), (3.0, -4.0, 100.0))
    pred = pose(rot_z(45), (3.0, -4.0, 107.5))
    m = pose_metrics(pred[None], gt[None], CUBE, diameter_mm=50.0, K=K)
    assert m.xy_error_mm == 0.0
    assert m.z_error_mm == pytest.approx(7.5)
    assert m.trans_error_mm == pytest.approx(7.5)
    assert xy_error_mm(pred[:, 3], gt[:, 3]) == 0.0
    assert z_error_mm(pred[:, 3], gt[:, 3]) == pytest.approx(7.5)


def test_proj2d_hand_computed():
    # Planar model at depth 100 with fx = 500: a 1 mm x-shift moves every projection by exactly 5 px.
    planar = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 10.0, 0.0], [-20.0, 6.0, 0.0]])
    gt = pose(t=(0.0, 0.0, 100.0))
    pred = pose(t=(1.0, 0.0, 100.0))
    d = proj2d_distance_px(pred[:3, :3], pred[:, 3], gt[:3, :3], gt[:, 3], planar, K)
    assert d == 5.0
    assert proj2d_pass(d) == np.False_  # exactly at the threshold fails
    m = pose_metrics(pred[None], gt[None], planar, diameter_mm=40.0, K=K)
    assert m.proj2d_5px == 0.0
    just_below = pose(t=(0.999, 0.0, 100.0))
    m = pose_metrics(just_below[None], gt[None], planar, diameter_mm=40.0, K=K)
    assert m.per_frame["proj2d_px"][0] == pytest.approx(4.995)
    assert m.proj2d_5px == 1.0


def test_proj2d_per_frame_K_matches_shared_K():
    rng = np.random.default_rng(0)
    R = Rotation.random(3, random_state=2).as_matrix()
    t_g = np.array([[0.0, 0.0, 100.0], [5.0, 5.0, 120.0], [-5.0, 2.0, 90.0]])
    t_p = t_g + rng.normal(0, 1, (3, 3))
    shared = proj2d_distance_px(R, t_p, R, t_g, CUBE, K)
    per = proj2d_distance_px(R, t_p, R, t_g, CUBE, np.broadcast_to(K, (3, 3, 3)).copy())
    np.testing.assert_allclose(per, shared)
    K2 = np.stack([K, K * [[2.0], [2.0], [1.0]], K])  # doubled focal/principal point on frame 1
    doubled = proj2d_distance_px(R, t_p, R, t_g, CUBE, K2)
    np.testing.assert_allclose(doubled, shared * [1.0, 2.0, 1.0])
    P_p = np.concatenate([R, t_p[..., None]], axis=2)
    P_g = np.concatenate([R, t_g[..., None]], axis=2)
    m = pose_metrics(P_p, P_g, CUBE, 20.0, K2)
    np.testing.assert_allclose(m.per_frame["proj2d_px"], doubled)


# ---------------------------------------------------------------------------------------------------- thresholds


def test_add_threshold_edges_helper():
    assert add_pass(np.nextafter(5.0, 0.0), 50.0)
    assert not add_pass(5.0, 50.0)  # 0.1 * 50 == 5.0 exactly: fails
    assert not add_pass(np.nextafter(5.0, 6.0), 50.0)
    np.testing.assert_array_equal(add_pass([0.0, 4.999, 5.0, 5.001], 50.0), [True, True, False, False])


def test_add_threshold_edges_end_to_end():
    gt = pose(t=(0.0, 0.0, 100.0))
    pred = pose(t=(5.0, 0.0, 100.0))  # ADD = 5.0 exactly on the integer cube
    m = pose_metrics(pred[None], gt[None], CUBE, diameter_mm=50.0, K=K)
    assert m.add_mean_mm == 5.0
    assert m.add_10 == 0.0  # exactly at 0.1 * diameter fails
    assert pose_metrics(pred[None], gt[None], CUBE, diameter_mm=50.001, K=K).add_10 == 1.0
    assert pose_metrics(pred[None], gt[None], CUBE, diameter_mm=49.999, K=K).add_10 == 0.0


def test_proj2d_threshold_edges_helper():
    np.testing.assert_array_equal(
        proj2d_pass([np.nextafter(5.0, 0.0), 5.0, np.nextafter(5.0, 6.0), np.inf, np.nan]),
        [True, False, False, False, False],
    )


def test_cmd5_edges_helper():
    below = np.nextafter(5.0, 0.0)
    np.testing.assert_array_equal(
        cmd_pass([below, 5.0, below, below, 5.001, 0.0], [below, below, 5.0, 5.001, 0.0, 0.0]),
        [True, False, False, False, False, True],
    )


def test_cmd5_edges_end_to_end():
    R_gt = Rotation.from_euler("xyz", [10, 20, 30], degrees=True).as_matrix()
    gt = pose(R_gt, (0.0, 0.0, 100.0))
    cases = [
        (4.99, (4.999, 0.0, 100.0), 1.0),  # both just below
        (4.99, (5.0, 0.0, 100.0), 0.0),  # translation exactly at 5 mm
        (5.01, (0.0, 0.0, 100.0), 0.0),  # rotation just above 5°
        (4.99, (0.0, 0.0, 105.001), 0.0),  # translation just above
    ]
    for deg, t_p, want in cases:
        pred = pose(Rotation.from_euler("y", deg, degrees=True).as_matrix() @ R_gt, t_p)
        m = pose_metrics(pred[None], gt[None], CUBE, 50.0, K)
        assert m.cmd5 == want, (deg, t_p, m.trans_error_mm, m.rot_error_deg)


# ---------------------------------------------------------------------------------------------------- spearman


def test_spearman_monotone_and_reversed():
    gt = pose(t=(0.0, 0.0, 100.0))
    # frame k: z offset k -> ADD = k (translation only); xy error constant 0 -> NaN
    up = batch(*[pose(t=(0.0, 0.0, 100.0 + k)) for k in range(1, 6)])
    gts = np.broadcast_to(gt, up.shape).copy()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = pose_metrics(up, gts, CUBE, 50.0, K)
    assert m.spearman_z_add == pytest.approx(1.0)
    assert math.isnan(m.spearman_xy_add)
    # frame k: z offset 0.1k rising, x offset 10-k falling -> ADD falling, so z vs ADD is -1, xy vs ADD +1
    down = batch(*[pose(t=(10.0 - k, 0.0, 100.0 + 0.1 * k)) for k in range(1, 6)])
    m = pose_metrics(down, gts, CUBE, 50.0, K)
    assert m.spearman_z_add == pytest.approx(-1.0)
    assert m.spearman_xy_add == pytest.approx(1.0)
    # direct
    assert spearman([1, 2, 3, 4], [1, 4, 9, 16]) == pytest.approx(1.0)
    assert spearman([1, 2, 3, 4], [16, 9, 4, 1]) == pytest.approx(-1.0)


@given(
    st.lists(st.tuples(st.integers(-3, 3), st.floats(-1e3, 1e3, allow_nan=False)), min_size=2, max_size=40),
)
def test_spearman_is_scipys_with_ties(pairs) -> None:
    """Integer values give ties; the ranks are scipy's ``rankdata(..., "average")`` and the correlation its
    ``spearmanr``."""
    from scipy.stats import rankdata, spearmanr

    a, b = (np.array(v, dtype=np.float64) for v in zip(*pairs, strict=True))
    np.testing.assert_array_equal(average_ranks(a), rankdata(a, "average"))
    if np.all(a == a[0]) or np.all(b == b[0]):
        assert math.isnan(spearman(a, b))
    else:
        assert spearman(a, b) == pytest.approx(float(spearmanr(a, b).statistic), abs=1e-12)


def test_spearman_nan_cases_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert math.isnan(spearman([1.0], [2.0]))
        assert math.isnan(spearman([], []))
        assert math.isnan(spearman([1.0, 1.0, 1.0], [1.0, 2.0, 3.0]))
        assert math.isnan(spearman([1.0, 2.0, 3.0], [7.0, 7.0, 7.0]))
        assert math.isnan(spearman([1.0, np.nan, 3.0], [1.0, 2.0, 3.0]))
        gt = pose()
        m = pose_metrics(pose(t=(1.0, 2.0, 103.0))[None], gt[None], CUBE, 50.0, K)
    assert math.isnan(m.spearman_z_add) and math.isnan(m.spearman_xy_add)
    with pytest.raises(ValueError, match="same length"):
        spearman([1, 2], [1, 2, 3])


# ---------------------------------------------------------------------------------------------------- container


def test_pose_metrics_container():
    R = Rotation.random(4, random_state=3).as_matrix()
    t = np.array([[0.0, 0.0, 100.0]] * 4)
    P_g = np.concatenate([R, t[..., None]], axis=2)
    P_p = P_g.copy()
    P_p[:, :, 3] += [[1.0, 0, 0], [0, 2.0, 0], [0, 0, 30.0], [0, 0, 0]]
    m = pose_metrics(P_p, P_g, CUBE, 20.0, K)
    d = m.as_dict()
    assert all(isinstance(v, float) for v in d.values())
    assert set(d) == {
        "trans_error_mm",
        "rot_error_deg",
        "rot_error_sym_deg",
        "add_10",
        "add_mean_mm",
        "adds_10",
        "adds_mean_mm",
        "proj2d_5px",
        "cmd5",
        "xy_error_mm",
        "z_error_mm",
        "spearman_z_add",
        "spearman_xy_add",
        "n_frames",
    }
    assert d["n_frames"] == 4.0
    assert d["trans_error_mm"] == pytest.approx((1 + 2 + 30 + 0) / 4)
    # ADD threshold 0.1 * 20 = 2 mm: frame 1 (ADD exactly 2) fails, frame 2 (30 mm) fails
    assert d["add_10"] == 0.5 and d["cmd5"] == 0.75
    assert tuple(m.per_frame) == PER_FRAME_KEYS
    assert all(v.shape == (4,) for v in m.per_frame.values())
    rows = m.per_frame_table()
    assert len(rows) == 4 and [r["frame"] for r in rows] == [0, 1, 2, 3]
    assert rows[2]["z_error_mm"] == pytest.approx(30.0) and rows[2]["add_10"] is False
    assert rows[3]["trans_error_mm"] == 0.0 and rows[3]["cmd5"] is True
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.add_10 = 1.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        m.per_frame["add_mm"] = np.zeros(4)  # type: ignore[index]
    with pytest.raises(ValueError):
        m.per_frame["add_mm"][0] = 1.0


def test_single_frame_functions_without_batch_axis():
    assert trans_error_mm(np.array([3.0, 4.0, 0.0]), np.zeros(3)) == 5.0
    assert np.shape(rot_error_deg(np.eye(3), np.eye(3))) == ()
    assert np.shape(add_distance_mm(np.eye(3), np.zeros(3), np.eye(3), np.ones(3), CUBE)) == ()


# ---------------------------------------------------------------------------------------------------- properties

seeds = st.integers(0, 2**31)
vec3 = st.tuples(*[st.floats(-200, 200, allow_nan=False)] * 3).map(np.array)


@settings(max_examples=60, deadline=None)
@given(seeds, seeds, vec3, vec3)
def test_errors_nonnegative_and_symmetric(s1, s2, t1, t2):
    R1 = Rotation.random(random_state=s1).as_matrix()
    R2 = Rotation.random(random_state=s2).as_matrix()
    e_t = trans_error_mm(t1, t2)
    assert e_t >= 0 and e_t == trans_error_mm(t2, t1)
    e_r = rot_error_deg(R1, R2)
    assert 0 <= e_r <= 180
    assert e_r == pytest.approx(rot_error_deg(R2, R1), abs=1e-6)
    assert rot_error_deg(R1, R1) == pytest.approx(0.0, abs=1e-5)
    assert xy_error_mm(t1, t2) >= 0 and z_error_mm(t1, t2) >= 0
    assert xy_error_mm(t1, t2) ** 2 + z_error_mm(t1, t2) ** 2 == pytest.approx(e_t**2, rel=1e-9, abs=1e-9)
    assert rot_error_deg(R1, R2) == pytest.approx(Rotation.from_matrix(R1 @ R2.T).magnitude() * 180 / math.pi, abs=1e-4)


@settings(max_examples=40, deadline=None)
@given(seeds, seeds, seeds, vec3, vec3)
def test_add_ge_adds_ge_zero(s_pts, s1, s2, t1, t2):
    pts = np.random.default_rng(s_pts).uniform(-10, 10, (50, 3))
    R1 = Rotation.random(random_state=s1).as_matrix()
    R2 = Rotation.random(random_state=s2).as_matrix()
    add = add_distance_mm(R1, t1, R2, t2, pts)
    adds = adds_distance_mm(R1, t1, R2, t2, pts)
    assert add >= adds - 1e-9 >= -1e-9
    assert add == pytest.approx(add_distance_mm(R2, t2, R1, t1, pts))
    assert add_distance_mm(R1, t1, R1, t1, pts) == pytest.approx(0.0, abs=1e-9)
    assert adds_distance_mm(R1, t1, R1, t1, pts) == pytest.approx(0.0, abs=1e-9)


def _frames(n: int, seed: int, rot_deg: float, trans_mm: float) -> tuple[np.ndarray, ...]:
    """n ground-truth poses and predictions off by about rot_deg / trans_mm: R_p, t_p, R_g, t_g."""
    rng = np.random.default_rng(seed)
    R_g = random_rotations(seed, n)
    R_p = Rotation.from_rotvec(rng.normal(size=(n, 3)) * np.radians(rot_deg)).as_matrix() @ R_g
    t_g = rng.uniform(-20, 20, (n, 3)) + [0, 0, 100]
    return R_p, t_g + rng.normal(0, trans_mm, (n, 3)), R_g, t_g


@pytest.mark.parametrize(("rot_deg", "trans_mm"), [(0.0, 0.0), (2.0, 1.0), (30.0, 5.0), (150.0, 25.0)])
def test_adds_one_model_tree_equals_a_tree_per_frame(rot_deg, trans_mm):
    pts = np.random.default_rng(7).normal(size=(3000, 3)) * [6.0, 2.5, 2.5]
    R_p, t_p, R_g, t_g = _frames(12, 11, rot_deg, trans_mm)
    fast = adds_distance_mm(R_p, t_p, R_g, t_g, pts)
    ref = _adds_distance_mm_reference(R_p, t_p, R_g, t_g, pts)
    assert fast.shape == ref.shape == (12,)
    assert np.allclose(fast, ref, rtol=1e-9, atol=0 if rot_deg else 1e-12)
    # float32 network rotations (orthonormal to ~1e-7) take the one-tree path and agree as closely
    R32 = R_p.astype(np.float32).astype(np.float64)
    assert 0 < orthonormality_error(R32).max() < 1e-6
    fast32, ref32 = adds_distance_mm(R32, t_p, R_g, t_g, pts), _adds_distance_mm_reference(R32, t_p, R_g, t_g, pts)
    assert np.allclose(fast32, ref32, rtol=1e-9, atol=0 if rot_deg else 1e-12)


def test_adds_of_a_non_rotation_prediction_takes_the_per_frame_tree():
    pts = np.random.default_rng(8).normal(size=(500, 3)) * 4.0
    R_p, t_p, R_g, t_g = _frames(4, 12, 20.0, 3.0)
    R_p[1] *= 1.3  # raw, unprojected output: distances are not kept, so the model-frame query would be wrong
    R_p[2] = R_p[2] @ np.diag([1.0, 1.0, 1.0 + 1e-3])
    np.testing.assert_array_equal(
        adds_distance_mm(R_p, t_p, R_g, t_g, pts)[1:3],
        _adds_distance_mm_reference(R_p[1:3], t_p[1:3], R_g[1:3], t_g[1:3], pts),
    )


def test_adds_model_tree_is_cached_by_the_points_values():
    pts = np.random.default_rng(9).normal(size=(200, 3))
    original = pts.copy()
    tree, ordered = _model_tree(pts)
    assert _model_tree(pts.copy())[0] is tree  # same values, another array: the same tree
    assert sorted(map(tuple, ordered)) == sorted(map(tuple, pts))
    moved = pts.copy()
    moved[0] += 1.0
    assert _model_tree(moved)[0] is not tree
    pts[0] += 1.0  # a cached tree holds its own copy: mutating the caller's array cannot corrupt it
    held = tree.data.reshape(-1, 3)  # pykdtree keeps its points flat
    assert np.array_equal(held, ordered) and sorted(map(tuple, held)) == sorted(map(tuple, original))


@settings(max_examples=20, deadline=None)
@given(seeds, st.integers(1, 6))
def test_batched_matches_per_frame(seed, n):
    rng = np.random.default_rng(seed)
    R_p = Rotation.random(n, random_state=seed).as_matrix()
    R_g = Rotation.random(n, random_state=seed + 1).as_matrix()
    t_g = rng.uniform(-20, 20, (n, 3)) + [0, 0, 150]
    t_p = t_g + rng.normal(0, 3, (n, 3))
    m = pose_metrics(np.concatenate([R_p, t_p[..., None]], 2), np.concatenate([R_g, t_g[..., None]], 2), CUBE, 9.0, K)
    for i in range(n):
        assert m.per_frame["add_mm"][i] == pytest.approx(add_distance_mm(R_p[i], t_p[i], R_g[i], t_g[i], CUBE))
        assert m.per_frame["adds_mm"][i] == pytest.approx(adds_distance_mm(R_p[i], t_p[i], R_g[i], t_g[i], CUBE))
        assert m.per_frame["proj2d_px"][i] == pytest.approx(proj2d_distance_px(R_p[i], t_p[i], R_g[i], t_g[i], CUBE, K))
    assert m.add_mean_mm == pytest.approx(m.per_frame["add_mm"].mean())
    assert m.adds_mean_mm <= m.add_mean_mm + 1e-9


# ---------------------------------------------------------------------------------------------------- validation

GOOD = batch(pose(), pose(rot_z(10), (1.0, 2.0, 90.0)))


def _bad_rotation():
    P = GOOD.copy()
    P[1, :3, :3] *= 1.01
    return P


def _reflection():
    P = GOOD.copy()
    P[0, :3, :3] = np.diag([1.0, 1.0, -1.0])
    return P


def _nan(P):
    P = P.copy()
    P[1, 0, 3] = np.nan
    return P


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"P_pred": GOOD[:, :, :3]}, r"P_pred must be \(N,3,4\).*bare rotation"),
        ({"P_gt": GOOD[0]}, r"P_gt must be \(N,3,4\)"),
        ({"P_gt": GOOD[:1]}, "P_pred has 2 frames but P_gt has 1"),
        ({"P_pred": _nan(GOOD)}, r"P_pred has non-finite values.*\[1\]"),
        ({"P_gt": np.where(np.isnan(_nan(GOOD)), np.inf, GOOD)}, "P_gt has non-finite"),
        ({"model_points": CUBE.T}, r"model_points must have shape \(M,3\)"),
        ({"model_points": CUBE[:, :2]}, r"model_points must have shape \(M,3\)"),
        ({"model_points": np.zeros((0, 3))}, "model_points is empty"),
        ({"model_points": np.vstack([CUBE, [np.nan, 0, 0]])}, "model_points has non-finite"),
        ({"P_pred": GOOD[:0], "P_gt": GOOD[:0]}, r"no frames \(N == 0\)"),
        ({"P_gt": _bad_rotation()}, r"R_gt is not a rotation.*\[1\]"),
        ({"P_gt": _reflection()}, "R_gt is a reflection"),
        ({"diameter_mm": 0.0}, "diameter_mm must be a positive"),
        ({"diameter_mm": math.nan}, "diameter_mm must be a positive"),
        ({"K": np.eye(4)}, r"K must be \(3,3\) or \(N,3,3\)"),
        ({"K": np.stack([K] * 3)}, r"K must be \(3,3\) or \(N,3,3\) with N=2"),
        ({"K": K * np.nan}, "K has non-finite"),
    ],
)
def test_bad_inputs_raise(kwargs, match):
    args = {"P_pred": GOOD, "P_gt": GOOD, "model_points": CUBE, "diameter_mm": 10.0, "K": K} | kwargs
    with pytest.raises(ValueError, match=match):
        pose_metrics(**args)


def test_raw_prediction_need_not_be_rotation():
    P = GOOD.copy()
    P[:, :3, :3] *= 1.2  # scaled: not a rotation but finite
    m = pose_metrics(P, GOOD, CUBE, 10.0, K)
    assert np.all(np.isfinite(m.per_frame["add_mm"]))


def test_per_frame_function_shape_errors():
    with pytest.raises(ValueError, match=r"t_pred must have shape"):
        trans_error_mm(np.zeros((2, 2)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"R_gt must have shape"):
        rot_error_deg(np.eye(3), np.zeros((3, 4)))
    with pytest.raises(ValueError, match="disagree on the number of frames"):
        add_distance_mm(np.stack([np.eye(3)] * 2), np.zeros((3, 3)), np.eye(3), np.zeros(3), CUBE)
    with pytest.raises(ValueError, match=r"model points must have shape \(M,3\)"):
        adds_distance_mm(np.eye(3), np.zeros(3), np.eye(3), np.zeros(3), CUBE[:, :2])


# ---------------------------------------------------------------------------------------------------- symmetry


def test_rot_error_sym_is_the_minimum_over_the_group_and_official_without_one():
    R_gt = random_rotations(11, 5)
    half_turn = rot_z(180.0)
    group = np.stack([np.eye(3), half_turn])
    twin = R_gt @ half_turn  # the same picture for a model symmetric under the half turn
    np.testing.assert_allclose(rot_error_deg(twin, R_gt), 180.0, atol=1e-5)
    np.testing.assert_allclose(rot_error_sym_deg(twin, R_gt, group), 0.0, atol=1e-5)
    # a 10° error about the model's x axis stays 10° whichever twin it is measured against
    near = twin @ Rotation.from_euler("x", 10, degrees=True).as_matrix()
    np.testing.assert_allclose(rot_error_sym_deg(near, R_gt, group), 10.0, atol=1e-6)
    # no group (an asymmetric model): the official error
    np.testing.assert_array_equal(rot_error_sym_deg(near, R_gt), rot_error_deg(near, R_gt))
    assert (rot_error_sym_deg(near, R_gt, group) <= rot_error_deg(near, R_gt)).all()


def test_pose_metrics_reports_the_symmetry_aware_error_beside_the_official_one():
    R_gt = random_rotations(12, 3)
    t = np.array([[0.0, 0.0, 100.0]] * 3)
    P_g = np.concatenate([R_gt, t[..., None]], axis=2)
    P_p = np.concatenate([R_gt @ rot_z(180.0), t[..., None]], axis=2)
    group = np.stack([np.eye(3), rot_z(180.0)])
    m = pose_metrics(P_p, P_g, CUBE, 20.0, K, symmetries=group)
    assert m.rot_error_deg == pytest.approx(180.0, abs=1e-4) and m.rot_error_sym_deg == pytest.approx(0.0, abs=1e-4)
    assert m.per_frame["rot_error_sym_deg"].shape == (3,)
    assert pose_metrics(P_p, P_g, CUBE, 20.0, K).rot_error_sym_deg == pytest.approx(180.0, abs=1e-4)
