"""Tests of the CPU rasteriser and shading (pico_dist.synth.render)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import trimesh
from helpers import iou
from scipy.spatial.transform import Rotation

from pico_dist.synth.render import (
    Light,
    Material,
    Mesh,
    composite,
    concatenate,
    fractal_noise,
    rasterize,
    shade,
    tone_map,
)

K = np.array([[800.0, 0.0, 320.5], [0.0, 780.0, 240.25], [0.0, 0.0, 1.0]])
SIZE = (640, 480)  # (W, H)


def _rays(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rays K⁻¹[u, v, 1] (N,3) through pixel centres."""
    return np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, dtype=float)], axis=1)


def _front_triangle(verts: np.ndarray) -> Mesh:
    """A single triangle oriented towards the camera (its normal points at the camera)."""
    f = np.array([[0, 1, 2]])
    n = np.cross(verts[1] - verts[0], verts[2] - verts[0])
    if n @ verts.mean(0) > 0:
        f = f[:, ::-1].copy()
    return Mesh(verts, f)


def test_tilted_triangle_depth_is_analytic_plane_depth() -> None:
    verts = np.array([[-40.0, -30.0, 150.0], [50.0, -20.0, 220.0], [0.0, 45.0, 180.0]])
    buf = rasterize(_front_triangle(verts), K, SIZE)
    n = np.cross(verts[1] - verts[0], verts[2] - verts[0])
    d = n @ verts[0]
    v, u = np.nonzero(buf.mask)
    assert len(u) > 5000
    z_plane = d / (_rays(u.astype(float), v.astype(float)) @ n)  # X = z r on the plane n·X = d
    np.testing.assert_allclose(buf.depth[v, u], z_plane, rtol=1e-9)
    # the centroid's pixel is covered and has the plane depth
    c = K @ verts.mean(0)
    uc, vc = int(round(c[0] / c[2])), int(round(c[1] / c[2]))
    assert buf.mask[vc, uc]
    assert buf.depth[vc, uc] == pytest.approx(d / (_rays(np.array([uc]), np.array([vc]))[0] @ n), rel=1e-9)


def test_pixel_coverage_matches_pixel_centre_convention() -> None:
    # axis-aligned square at z = 100 whose projected edges lie exactly half-way between pixel centres
    z = 100.0
    u0, u1, v0, v1 = 99.5, 199.5, 49.5, 149.5  # covers centres u = 100..199, v = 50..149
    X = lambda u, v: [(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z]  # noqa: E731
    verts = np.array([X(u0, v0), X(u1, v0), X(u1, v1), X(u0, v1)])
    mesh = Mesh(verts, np.array([[0, 2, 1], [0, 3, 2]]))
    buf = rasterize(mesh, K, SIZE, cull_backfaces=False)
    expected = np.zeros((SIZE[1], SIZE[0]), dtype=bool)
    expected[50:150, 100:200] = True
    assert (buf.mask == expected).all()
    assert np.allclose(buf.depth[buf.mask], z)


def test_outside_pixels_are_background() -> None:
    verts = np.array([[-5.0, -5.0, 100.0], [5.0, -5.0, 100.0], [0.0, 5.0, 100.0]])
    buf = rasterize(_front_triangle(verts), K, SIZE, object_id=7)
    assert np.isinf(buf.depth[0, 0]) and buf.face[0, 0] == -1 and buf.object_id[0, 0] == -1
    assert buf.depth_or_zero()[0, 0] == 0.0
    assert (buf.object_id[buf.mask] == 7).all()
    assert 0 < buf.mask.sum() < 0.02 * buf.mask.size


def test_zbuffer_picks_nearest_surface_whatever_the_order() -> None:
    near = np.array([[-20.0, -20.0, 100.0], [20.0, -20.0, 100.0], [0.0, 20.0, 100.0]])
    far = near * np.array([2.5, 2.5, 1.0]) + np.array([0.0, 0.0, 50.0])  # larger on screen than near
    for order in ((near, far), (far, near)):
        mesh = concatenate([_front_triangle(order[0]), _front_triangle(order[1])])
        buf = rasterize(mesh, K, SIZE)
        c = (K @ near.mean(0))[:2] / near.mean(0)[2]
        u, v = int(round(c[0])), int(round(c[1]))
        assert buf.depth[v, u] == pytest.approx(100.0)
        # pixels covered only by the far triangle keep its depth
        only_far = buf.mask & (np.abs(buf.depth - 150.0) < 1e-6)
        assert only_far.sum() > 100
        assert set(np.unique(buf.depth[buf.mask]).round(6)) <= {100.0, 150.0}


def test_cube_depth_and_nearest_face() -> None:
    cube = trimesh.creation.box(extents=(20.0, 20.0, 20.0))
    mesh = Mesh(np.asarray(cube.vertices) + [0.0, 0.0, 120.0], np.asarray(cube.faces))
    buf = rasterize(mesh, K, SIZE)
    # the ray through the principal point hits the front face z = 110
    u, v = int(round(K[0, 2])), int(round(K[1, 2]))
    assert buf.depth[v, u] == pytest.approx(110.0, abs=1e-9)
    # every covered pixel shows the front face (seen head-on, side faces are edge-on or hidden)
    assert np.allclose(buf.depth[buf.mask], 110.0)


def test_backface_culling_and_near_plane() -> None:
    verts = np.array([[-5.0, -5.0, 100.0], [5.0, -5.0, 100.0], [0.0, 5.0, 100.0]])
    front = _front_triangle(verts)
    back = Mesh(verts, front.faces[:, ::-1].copy())
    assert rasterize(front, K, SIZE).mask.any()
    assert not rasterize(back, K, SIZE).mask.any()
    assert rasterize(back, K, SIZE, cull_backfaces=False).mask.any()
    behind = Mesh(verts * [1, 1, 0] + [0, 0, 0.5], front.faces)  # z = 0.5 mm < near plane
    assert not rasterize(behind, K, SIZE, cull_backfaces=False).mask.any()


def test_perspective_correct_barycentrics_and_normals() -> None:
    rot = Rotation.from_euler("xyz", [30, -40, 10], degrees=True).as_matrix()
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=15.0)
    mesh = Mesh.from_trimesh(sphere).transformed(rot, np.array([10.0, -5.0, 160.0]))
    buf = rasterize(mesh, K, SIZE)
    v, u = np.nonzero(buf.mask)
    X_bary = np.einsum("mk,mkj->mj", buf.bary[v, u].astype(float), mesh.vertices[mesh.faces[buf.face[v, u]]])
    X_ray = _rays(u.astype(float), v.astype(float)) * buf.depth[v, u][:, None]
    np.testing.assert_allclose(X_bary, X_ray, atol=1e-3)  # float32 barycentrics
    n = buf.normal[v, u]
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
    assert ((n * X_ray).sum(1) < 0).all()  # normals face the camera
    radial = (X_ray - [10.0, -5.0, 160.0]) / 15.0
    assert np.median((n * radial).sum(1)) > 0.99  # smooth normals of a sphere ≈ radial direction


def test_box_silhouette_matches_convex_hull_of_projected_vertices() -> None:
    rng = np.random.default_rng(3)
    for _ in range(5):
        box = trimesh.creation.box(extents=rng.uniform(10, 40, 3))
        R = Rotation.random(random_state=rng).as_matrix()
        t = np.array([rng.uniform(-20, 20), rng.uniform(-15, 15), rng.uniform(120, 250)])
        mesh = Mesh(np.asarray(box.vertices), np.asarray(box.faces)).transformed(R, t)
        buf = rasterize(mesh, K, SIZE)
        uvw = mesh.vertices @ K.T
        uv = uvw[:, :2] / uvw[:, 2:]
        hull = cv2.convexHull(np.round(uv * 256).astype(np.int32))
        ref = np.zeros((SIZE[1], SIZE[0]), np.uint8)
        cv2.fillPoly(ref, [hull], 1, lineType=cv2.LINE_8, shift=8)
        assert iou(buf.mask, ref.astype(bool)) > 0.97


def test_composite_equals_single_zbuffer() -> None:
    rng = np.random.default_rng(5)
    parts = []
    for k in range(3):
        box = trimesh.creation.box(extents=rng.uniform(10, 30, 3))
        R = Rotation.random(random_state=rng).as_matrix()
        t = np.array([rng.uniform(-10, 10), rng.uniform(-10, 10), 150.0 + 10 * k])
        parts.append(Mesh(np.asarray(box.vertices), np.asarray(box.faces)).transformed(R, t))
    bufs = [rasterize(p, K, SIZE, object_id=i) for i, p in enumerate(parts)]
    comp = composite(bufs)
    whole = rasterize(concatenate(parts), K, SIZE)
    assert (comp.mask == whole.mask).all()
    np.testing.assert_allclose(comp.depth[comp.mask], whole.depth[whole.mask])
    assert set(np.unique(comp.object_id[comp.mask])) <= {0, 1, 2}


def test_mesh_validation_errors() -> None:
    with pytest.raises(ValueError, match="vertices"):
        Mesh(np.zeros((3, 2)), np.array([[0, 1, 2]]))
    with pytest.raises(ValueError, match="index"):
        Mesh(np.zeros((3, 3)), np.array([[0, 1, 3]]))
    with pytest.raises(ValueError, match="normals"):
        Mesh(np.zeros((3, 3)), np.array([[0, 1, 2]]), normals=np.zeros((2, 3)))


def test_shading_highlight_and_range() -> None:
    light = Light((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), 1.0, 100.0, (0.05,) * 3, (0.3, 0.1, 0.1), (0.6, 0.3, 0.3))
    metal = Material(albedo=(0.15,) * 3, specular=(0.7,) * 3, shininess=60.0)
    P = np.array([[0.0, 0.0, 100.0], [0.0, 0.0, 100.0], [0.0, 0.0, 200.0]])
    facing = np.array([0.0, 0.0, -1.0])
    tilted = np.array([0.0, np.sin(1.0), -np.cos(1.0)])
    rgb = shade(P, np.stack([facing, tilted, facing]), np.zeros(3, dtype=np.int64), [metal], light)
    assert np.isfinite(rgb).all() and (rgb >= 0).all()
    assert rgb[0].mean() > 2 * rgb[1].mean()  # highlight where the normal faces the endoscope light
    assert rgb[0].mean() > rgb[2].mean()  # inverse-square falloff
    out = tone_map(np.array([[0.0, 0.5, 50.0]], dtype=np.float32))
    assert out.min() >= 0.0 and out.max() <= 1.0


def test_fractal_noise_is_seeded_and_normalised() -> None:
    a = fractal_noise(np.random.default_rng(1), (60, 90))
    b = fractal_noise(np.random.default_rng(1), (60, 90))
    c = fractal_noise(np.random.default_rng(2), (60, 90))
    assert a.shape == (60, 90) and a.dtype == np.float32
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert abs(float(a.mean())) < 1e-4 and float(a.std()) == pytest.approx(1.0, rel=1e-3)
