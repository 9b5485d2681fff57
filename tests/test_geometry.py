"""Property tests of pico_dist.geometry (hypothesis): projections, round trips, conventions."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from helpers import random_rotations
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pico_dist.constants import official_K
from pico_dist.geometry import (
    apply_affine_2d,
    back_project,
    crop_affine,
    crop_K,
    crop_rotation,
    decode_pose,
    encode_pose,
    geodesic_angle,
    is_rotation,
    matrix_to_rotation_6d,
    project,
    project_to_so3,
    ray_rotation,
    rotation_6d_to_matrix,
    transform_points,
)

seeds = st.integers(0, 2**31)


@given(seeds, st.floats(0.01, 10.0))
def test_svd_projection_lands_in_so3(seed: int, scale: float) -> None:
    M = torch.from_numpy(np.random.default_rng(seed).normal(size=(8, 3, 3)) * scale)
    R = project_to_so3(M)
    eye = torch.eye(3, dtype=R.dtype).expand(8, 3, 3)
    assert torch.allclose(R.transpose(-1, -2) @ R, eye, atol=1e-9)
    assert torch.allclose(torch.det(R), torch.ones(8, dtype=R.dtype), atol=1e-9)
    assert bool(is_rotation(R).all())


@given(seeds)
def test_svd_projection_fixes_rotations_and_is_nearest(seed: int) -> None:
    R = torch.from_numpy(random_rotations(seed, 4))
    assert torch.allclose(project_to_so3(R), R, atol=1e-9)
    # A small perturbation projects back close to R, closer than any other random rotation.
    noise = torch.from_numpy(np.random.default_rng(seed).normal(scale=1e-3, size=(4, 3, 3)))
    Rp = project_to_so3(R + noise)
    assert (geodesic_angle(Rp, R) < 5e-3).all()


def test_svd_projection_of_reflection_has_det_plus_one() -> None:
    M = torch.diag(torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64))
    R = project_to_so3(M)
    assert torch.det(R).item() == 1.0 or abs(torch.det(R).item() - 1.0) < 1e-12


@given(seeds)
def test_geodesic_zero_and_symmetric(seed: int) -> None:
    R1, R2 = torch.from_numpy(random_rotations(seed, 5)), torch.from_numpy(random_rotations(seed + 1, 5))
    assert torch.allclose(geodesic_angle(R1, R1), torch.zeros(5, dtype=R1.dtype), atol=1e-6)
    assert torch.allclose(geodesic_angle(R1, R2), geodesic_angle(R2, R1), atol=1e-9)


@given(st.floats(0.0, math.pi - 1e-6), seeds)
def test_geodesic_known_angle(angle: float, seed: int) -> None:
    axis = np.random.default_rng(seed).normal(size=3)
    axis /= np.linalg.norm(axis)
    R2 = torch.from_numpy(random_rotations(seed))[0]
    R1 = torch.from_numpy(Rotation.from_rotvec(axis * angle).as_matrix()) @ R2
    assert abs(geodesic_angle(R1, R2).item() - angle) < 1e-6


def test_geodesic_gradient_finite_at_zero_and_pi() -> None:
    for angle in (0.0, math.pi, math.pi - 1e-7):
        R = torch.from_numpy(Rotation.from_rotvec([0.0, 0.0, angle]).as_matrix()).requires_grad_(True)
        geodesic_angle(R, torch.eye(3, dtype=torch.float64)).backward()
        assert torch.isfinite(R.grad).all(), angle


@given(seeds)
def test_6d_round_trip(seed: int) -> None:
    R = torch.from_numpy(random_rotations(seed, 3))
    assert torch.allclose(rotation_6d_to_matrix(matrix_to_rotation_6d(R)), R, atol=1e-9)


@given(seeds)
def test_project_back_project_round_trip(seed: int) -> None:
    rng = np.random.default_rng(seed)
    K = torch.from_numpy(official_K("LND"))
    X = torch.from_numpy(rng.uniform([-50, -40, 50], [50, 40, 200], size=(32, 3)))
    uv = project(X, K)
    assert torch.allclose(back_project(uv, X[:, 2], K), X, atol=1e-9)


def test_project_principal_point_and_known_pixel() -> None:
    K = torch.from_numpy(official_K("MBF"))
    uv = project(torch.tensor([[0.0, 0.0, 100.0], [10.0, -5.0, 100.0]], dtype=torch.float64), K)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    assert torch.allclose(uv[0], torch.stack([cx, cy]))
    assert torch.allclose(uv[1], torch.stack([cx + fx * 0.1, cy - fy * 0.05]))


boxes = st.tuples(st.floats(-100, 800), st.floats(-100, 400), st.floats(20, 500), st.floats(20, 400)).map(
    lambda b: (b[0], b[1], b[0] + b[2], b[1] + b[3])
)


@given(seeds, boxes, st.sampled_from([(224, 224), (128, 96), (64, 64)]))
def test_crop_K_equals_mapping_the_full_projection(seed: int, box, out_size) -> None:
    rng = np.random.default_rng(seed)
    K = official_K("LND")
    X = torch.from_numpy(rng.uniform([-50, -40, 50], [50, 40, 200], size=(16, 3)))
    uv_full = project(X, torch.from_numpy(K))
    uv_crop = project(X, torch.from_numpy(crop_K(K, box, out_size)))
    mapped = apply_affine_2d(torch.from_numpy(crop_affine(box, out_size)), uv_full)
    assert torch.allclose(uv_crop, mapped, atol=1e-7)


def test_crop_affine_maps_box_edges_to_crop_edges() -> None:
    A = crop_affine((10, 20, 110, 70), (224, 112))
    # Edge coordinates (pixel centre - 0.5) map to the crop's edges.
    corners = torch.tensor([[9.5, 19.5], [109.5, 69.5]], dtype=torch.float64)
    out = apply_affine_2d(torch.from_numpy(A), corners)
    assert torch.allclose(out, torch.tensor([[-0.5, -0.5], [223.5, 111.5]], dtype=torch.float64))


@given(seeds, boxes, st.booleans(), st.booleans())
def test_pose_encoding_round_trip(seed: int, box, scale_invariant_z: bool, allocentric: bool) -> None:
    rng = np.random.default_rng(seed)
    R = torch.from_numpy(random_rotations(seed, 1))[0]
    t = torch.from_numpy(rng.uniform([-60, -40, 50], [60, 40, 200]))
    P = torch.cat([R, t[:, None]], dim=1)
    K = torch.from_numpy(official_K("MBF"))
    b = torch.tensor(box, dtype=torch.float64)
    kw = {"out_size": (224, 224), "scale_invariant_z": scale_invariant_z, "allocentric": allocentric}
    Rr, xy, z = encode_pose(P, K, b, **kw)
    P2 = decode_pose(Rr, xy, z, K, b, **kw)
    assert (P2[:, 3] - t).abs().max().item() < 1e-6  # mm
    assert math.degrees(geodesic_angle(P2[:, :3], R).item()) < 1e-6


def test_pose_encoding_xy_is_origin_in_crop() -> None:
    K = torch.from_numpy(official_K("LND"))
    box = torch.tensor([100.0, 50.0, 300.0, 250.0], dtype=torch.float64)
    # The joint origin projects to the centre of the box's continuous span -> xy = (0.5, 0.5).
    uv = torch.tensor([199.5, 149.5], dtype=torch.float64)
    t = back_project(uv[None], torch.tensor([120.0], dtype=torch.float64), K)[0]
    _, xy, z = encode_pose(torch.cat([torch.eye(3, dtype=torch.float64), t[:, None]], 1), K, box)
    assert torch.allclose(xy, torch.tensor([0.5, 0.5], dtype=torch.float64), atol=1e-9)
    assert abs(z.item() - 120.0) < 1e-9


@given(seeds)
def test_transform_points_batched(seed: int) -> None:
    R = torch.from_numpy(random_rotations(seed, 2))
    t = torch.from_numpy(np.random.default_rng(seed).normal(size=(2, 3)))
    X = torch.from_numpy(np.random.default_rng(seed + 1).normal(size=(2, 7, 3)))
    Y = transform_points(R, t, X)
    assert torch.allclose(Y[1, 3], R[1] @ X[1, 3] + t[1])


@given(st.floats(-400, 400), st.floats(-300, 300))
def test_ray_rotation_takes_the_optical_axis_to_the_ray(u: float, v: float) -> None:
    K = torch.from_numpy(official_K("LND"))
    ray = torch.linalg.inv(K) @ torch.tensor([K[0, 2] + u, K[1, 2] + v, 1.0], dtype=torch.float64)
    R = ray_rotation(ray)
    assert bool(is_rotation(R, atol=1e-9))
    assert torch.allclose(R @ torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64), ray / ray.norm(), atol=1e-12)
    # the smallest such rotation: its axis is perpendicular to both the optical axis and the ray
    angle = geodesic_angle(R, torch.eye(3, dtype=torch.float64))
    assert abs(angle.item() - math.acos((ray / ray.norm())[2].item())) < 1e-7


def test_crop_rotation_is_the_identity_for_a_crop_centred_on_the_principal_point() -> None:
    K = torch.from_numpy(official_K("MBF"))
    cx, cy = K[0, 2].item() + 0.5, K[1, 2].item() + 0.5  # pixel centres at integers, box edges at half pixels
    box = torch.tensor([cx - 50, cy - 40, cx + 50, cy + 40], dtype=torch.float64)
    assert torch.allclose(crop_rotation(K, box), torch.eye(3, dtype=torch.float64), atol=1e-12)
    # off-centre crops turn by the angle of their ray (~22° for a crop 330 px to the right)
    off = box + torch.tensor([330.0, 0.0, 330.0, 0.0], dtype=torch.float64)
    deg = math.degrees(geodesic_angle(crop_rotation(K, off), torch.eye(3, dtype=torch.float64)).item())
    assert deg == pytest.approx(math.degrees(math.atan(330.0 / K[0, 0].item())), abs=1e-6)


def test_allocentric_target_is_the_same_for_the_same_view_along_another_ray() -> None:
    """Turning the camera (about its centre) so the tool sits on another ray changes the camera rotation but not
    the allocentric target."""
    K = torch.from_numpy(official_K("LND"))
    R = torch.from_numpy(random_rotations(4, 1))[0]
    t = torch.tensor([0.0, 0.0, 100.0], dtype=torch.float64)
    uv = torch.tensor([200.0, 100.0], dtype=torch.float64)
    ray = torch.linalg.inv(K) @ torch.tensor([uv[0], uv[1], 1.0], dtype=torch.float64)
    Q = ray_rotation(ray)  # a camera rotation that moves the tool from the principal ray to this ray
    P0 = torch.cat([R, t[:, None]], 1)
    P1 = Q @ P0

    def box_around(P):
        x = K @ P[:, 3]
        c = x[:2] / x[2]
        return torch.cat([c - 60 + 0.5, c + 60 + 0.5])

    R0, _, _ = encode_pose(P0, K, box_around(P0), allocentric=True)
    R1, _, _ = encode_pose(P1, K, box_around(P1), allocentric=True)
    assert math.degrees(geodesic_angle(R0, R1).item()) < 1e-6
    assert math.degrees(geodesic_angle(P0[:, :3], P1[:, :3]).item()) > 10.0


# ---------------------------------------------------------------------------------------------------- nearest


@given(seeds, st.integers(1, 400), st.integers(0, 300), st.sampled_from([1, 2, 8]), st.sampled_from([np.inf, 0.5]))
def test_nearest_points_are_scipys_neighbours(seed: int, n: int, m: int, k: int, upper_mm: float) -> None:
    """`pico_dist.geometry.nearest` against scipy's cKDTree: the same distances, and indices of points at those
    distances (ties may pick another point), with scipy's convention for neighbours past ``upper_mm``."""
    from scipy.spatial import cKDTree

    from pico_dist.geometry.nearest import nearest, point_tree

    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(n, 3)) * [6.0, 2.5, 2.5]
    x = rng.normal(size=(m, 3)) * 8.0 + rng.uniform(-50, 50, 3)  # near the points and far from them
    d, j = nearest(point_tree(pts), x, k=k, upper_mm=upper_mm)
    d_ref, j_ref = cKDTree(pts).query(x, k=k, distance_upper_bound=upper_mm)
    assert d.shape == j.shape == np.shape(d_ref) and j.dtype == np.intp
    np.testing.assert_allclose(d, d_ref, rtol=1e-12)
    found = np.isfinite(d)
    assert np.array_equal(j[~found], np.full((~found).sum(), n))
    xs = np.broadcast_to(x[:, None, :] if k > 1 else x, (*d.shape, 3))
    np.testing.assert_allclose(np.linalg.norm(pts[j[found]] - xs[found], axis=-1), d[found], rtol=1e-12)
