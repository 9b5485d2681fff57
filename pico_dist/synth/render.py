"""CPU rendering for the synthetic generator: a vectorised numpy z-buffer rasteriser and metallic shading.

No OpenGL and no display. Conventions (the same as `pico_dist.geometry.camera`):

- Camera frame OpenCV: x right, y down, z forward; points in mm; ``depth`` is the camera z (mm), not the
  distance along the ray.
- Pixel convention: the centre of pixel column ``i`` is at ``u = i`` (OpenCV K); a pixel is covered by a
  triangle when its centre lies inside the projected triangle.
- Rasterisation is scanline-vectorised: each triangle is expanded into (triangle, row) pairs, each pair into
  the exact pixel span of the row, so the work is proportional to the covered area (plus one pair per row),
  not to bounding boxes. The nearest fragment per pixel wins (lexsort on (pixel, depth)). Depth and normals
  are interpolated perspective-correctly (``1/z`` is affine in screen space), so a plane renders with its
  exact analytic depth.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import cv2
import numpy as np
import trimesh

#: Default near plane, mm: triangles with a vertex closer than this are dropped (no clipping).
NEAR_MM = 1.0


def _row_norm(v: np.ndarray) -> np.ndarray:
    """Euclidean norm over the last axis (..., 1), keepdims; faster than np.linalg.norm for (M,3)."""
    return np.sqrt(np.einsum("...i,...i->...", v, v))[..., None]


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh as plain arrays.

    vertices (V,3) float64 mm, faces (F,3) int64, normals (V,3) float64 unit vertex normals (or None),
    face_material (F,) int64 material index per face (0 everywhere when not given).
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray | None = None
    face_material: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices, dtype=np.float64)
        f = np.asarray(self.faces, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3:
            raise ValueError(f"Mesh.vertices must be (V,3), got {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3:
            raise ValueError(f"Mesh.faces must be (F,3), got {f.shape}")
        if f.size and (f.min() < 0 or f.max() >= len(v)):
            raise ValueError("Mesh.faces index outside the vertex array")
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f)
        if self.normals is not None:
            n = np.asarray(self.normals, dtype=np.float64)
            if n.shape != v.shape:
                raise ValueError(f"Mesh.normals must be {v.shape}, got {n.shape}")
            object.__setattr__(self, "normals", n)
        m = np.asarray(self.face_material, dtype=np.int64)
        if m.size == 0:
            m = np.zeros(len(f), dtype=np.int64)
        if m.shape != (len(f),):
            raise ValueError(f"Mesh.face_material must be ({len(f)},), got {m.shape}")
        object.__setattr__(self, "face_material", m)

    def transformed(self, R: np.ndarray, t: np.ndarray) -> Mesh:
        """The mesh under ``x' = R x + t`` (R (3,3), t (3,) mm); normals rotate with R."""
        R = np.asarray(R, dtype=np.float64)
        t = np.asarray(t, dtype=np.float64).reshape(3)
        normals = None if self.normals is None else self.normals @ R.T
        return Mesh(self.vertices @ R.T + t, self.faces, normals, self.face_material)

    @staticmethod
    def from_trimesh(mesh: trimesh.Trimesh, material: int | np.ndarray = 0, smooth: bool = True) -> Mesh:
        """Convert a trimesh; ``smooth`` splits vertices at sharp creases (trimesh ``smooth_shade``) so that
        flat faces shade flat and curved ones smooth. ``material`` is one index or (F,) per face."""
        face_mat = np.broadcast_to(np.asarray(material, dtype=np.int64), (len(mesh.faces),)).copy()
        if smooth:
            shaded = trimesh.graph.smooth_shade(mesh, angle=np.radians(35.0), facet_minarea=None)
            comps = shaded.metadata.get("original_components")
            if comps is not None:  # smooth_shade regroups faces: face i of `shaded` is face order[i]
                order = np.concatenate([np.asarray(c, dtype=np.int64).reshape(-1) for c in comps])
                if len(order) != len(face_mat):
                    raise RuntimeError("smooth_shade changed the face count")
                face_mat = face_mat[order]
            mesh = shaded
        return Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), np.asarray(mesh.vertex_normals), face_mat)


def concatenate(meshes: Sequence[Mesh]) -> Mesh:
    """One mesh holding all ``meshes`` (faces re-indexed, materials kept)."""
    if not meshes:
        raise ValueError("concatenate needs at least one mesh")
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    has_normals = all(m.normals is not None for m in meshes)
    return Mesh(
        np.concatenate([m.vertices for m in meshes]),
        np.concatenate([m.faces + o for m, o in zip(meshes, offsets, strict=True)]),
        np.concatenate([m.normals for m in meshes]) if has_normals else None,
        np.concatenate([m.face_material for m in meshes]),
    )


@dataclass
class RasterBuffer:
    """Result of `rasterize` for an image of ``size`` = (W, H) px, stored sparsely: one entry per covered pixel.

    px_index (M,) int64 flat pixel indices ``y * W + x``, strictly increasing; px_depth (M,) float64 camera z
    mm; px_face (M,) int64 face index; px_bary (M,3) float32 perspective-correct barycentrics; px_normal
    (M,3) float32 unit camera-frame normal facing the camera (zero when the mesh has no normals);
    px_material (M,) int64; px_object (M,) int64 object id.

    Dense (H,W[,3]) views are computed on first access: `depth` (``inf`` on background), `face` (-1),
    `bary`, `normal` (0), `material` (-1), `object_id` (-1), `mask` (bool).
    """

    size: tuple[int, int]
    px_index: np.ndarray
    px_depth: np.ndarray
    px_face: np.ndarray
    px_bary: np.ndarray
    px_normal: np.ndarray
    px_material: np.ndarray
    px_object: np.ndarray

    @property
    def count(self) -> int:
        """Number of covered pixels."""
        return len(self.px_index)

    def _dense(self, values: np.ndarray, fill: float, dtype: type) -> np.ndarray:
        W, H = self.size
        shape = (H * W,) + values.shape[1:]
        out: np.ndarray = np.full(shape, fill, dtype=dtype)
        out[self.px_index] = values
        return out.reshape((H, W) + values.shape[1:])

    @cached_property
    def mask(self) -> np.ndarray:
        """(H,W) bool, True where a surface was rasterised."""
        return self._dense(np.ones(self.count, dtype=bool), False, bool)

    @cached_property
    def depth(self) -> np.ndarray:
        """(H,W) float64 camera z mm, ``inf`` on background."""
        return self._dense(self.px_depth, np.inf, np.float64)

    @cached_property
    def face(self) -> np.ndarray:
        """(H,W) int64 face index, -1 on background."""
        return self._dense(self.px_face, -1, np.int64)

    @cached_property
    def bary(self) -> np.ndarray:
        """(H,W,3) float32 barycentrics, 0 on background."""
        return self._dense(self.px_bary, 0.0, np.float32)

    @cached_property
    def normal(self) -> np.ndarray:
        """(H,W,3) float32 unit normals, 0 on background."""
        return self._dense(self.px_normal, 0.0, np.float32)

    @cached_property
    def material(self) -> np.ndarray:
        """(H,W) int64 material index, -1 on background."""
        return self._dense(self.px_material, -1, np.int64)

    @cached_property
    def object_id(self) -> np.ndarray:
        """(H,W) int64 object id, -1 on background."""
        return self._dense(self.px_object, -1, np.int64)

    def depth_or_zero(self) -> np.ndarray:
        """(H,W) float32 depth mm with 0 on background (the SurgRIPE depth file convention)."""
        return self._dense(self.px_depth.astype(np.float32), 0.0, np.float32)

    def depth_at(self, px_index: np.ndarray) -> np.ndarray:
        """Depth mm (N,) float64 at flat pixel indices (N,), ``inf`` where this buffer is background."""
        px_index = np.asarray(px_index, dtype=np.int64)
        if self.count == 0:
            return np.full(len(px_index), np.inf)
        pos = np.clip(np.searchsorted(self.px_index, px_index), 0, self.count - 1)
        return np.where(self.px_index[pos] == px_index, self.px_depth[pos], np.inf)


def empty_buffer(size: tuple[int, int]) -> RasterBuffer:
    """A background-only buffer for an image ``size`` = (W, H) px."""
    z3 = np.zeros((0, 3), dtype=np.float32)
    e = np.zeros(0, dtype=np.int64)
    W, H = size
    return RasterBuffer((W, H), e, np.zeros(0), e, z3, z3, e, e)


def _row_spans(p: np.ndarray, H: int) -> tuple[np.ndarray, np.ndarray]:
    """Expand triangles into (triangle, row) pairs: p (T,3,2) px -> (tri (P,), y (P,)) rows inside [0, H)."""
    y_lo = np.clip(np.ceil(p[:, :, 1].min(1)), 0, H)
    y_hi = np.clip(np.floor(p[:, :, 1].max(1)) + 1, 0, H)
    n_rows = np.maximum(y_hi - y_lo, 0).astype(np.int64)
    tri = np.repeat(np.arange(len(p)), n_rows)
    start = np.cumsum(n_rows) - n_rows
    y = y_lo.astype(np.int64)[tri] + (np.arange(len(tri)) - start[tri])
    return tri, y


def _span_x(p: np.ndarray, tri: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact x-interval [x_min, x_max] (P,) px of triangle ``tri`` on the horizontal line ``y`` (P,)."""
    x_min = np.full(len(tri), np.inf)
    x_max = np.full(len(tri), -np.inf)
    yf = y.astype(np.float64)
    for a, b in ((0, 1), (1, 2), (2, 0)):
        pa, pb = p[tri, a], p[tri, b]
        lo = np.minimum(pa[:, 1], pb[:, 1])
        hi = np.maximum(pa[:, 1], pb[:, 1])
        ok = (yf >= lo) & (yf <= hi)
        dy = pb[:, 1] - pa[:, 1]
        flat = dy == 0
        s = np.where(flat, 0.0, (yf - pa[:, 1]) / np.where(flat, 1.0, dy))
        x = pa[:, 0] + s * (pb[:, 0] - pa[:, 0])
        x_min = np.where(ok, np.minimum(x_min, x), x_min)
        x_max = np.where(ok, np.maximum(x_max, x), x_max)
        # a horizontal edge on this row contributes both of its endpoints
        both = ok & flat
        x_min = np.where(both, np.minimum(x_min, np.minimum(pa[:, 0], pb[:, 0])), x_min)
        x_max = np.where(both, np.maximum(x_max, np.maximum(pa[:, 0], pb[:, 0])), x_max)
    return x_min, x_max


def _fragments(p: np.ndarray, W: int, H: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """All covered pixels of triangles p (T,3,2) px: (tri (M,), x (M,), y (M,), bary (M,3) screen-space)."""
    tri, y = _row_spans(p, H)
    x_min, x_max = _span_x(p, tri, y)
    x_lo = np.clip(np.ceil(x_min - 1e-9), 0, W)
    x_hi = np.clip(np.floor(x_max + 1e-9) + 1, 0, W)
    n = np.maximum(x_hi - x_lo, 0).astype(np.int64)
    keep = n > 0
    tri, y, x_lo, n = tri[keep], y[keep], x_lo[keep].astype(np.int64), n[keep]
    pair = np.repeat(np.arange(len(tri)), n)
    start = np.cumsum(n) - n
    x = x_lo[pair] + (np.arange(len(pair)) - start[pair])
    tri, y = tri[pair], y[pair]
    # screen-space barycentrics of the pixel centre (x, y)
    a, b, c = p[tri, 0], p[tri, 1], p[tri, 2]
    area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    xf, yf = x.astype(np.float64), y.astype(np.float64)
    w0 = (b[:, 0] - xf) * (c[:, 1] - yf) - (b[:, 1] - yf) * (c[:, 0] - xf)
    w1 = (c[:, 0] - xf) * (a[:, 1] - yf) - (c[:, 1] - yf) * (a[:, 0] - xf)
    lam = np.stack([w0, w1, area - w0 - w1], axis=1) / area[:, None]
    inside = (lam >= -1e-7).all(axis=1)
    return tri[inside], x[inside], y[inside], lam[inside]


def _visible_faces(
    mesh: Mesh, K: np.ndarray, W: int, H: int, cull_backfaces: bool, near_mm: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(face indices (F',), projected vertices (F',3,2) px, vertex depths (F',3) mm) of the faces that can be seen:
    every vertex at z >= ``near_mm``, facing the camera when ``cull_backfaces``, the projection touching the image."""
    tri_v = mesh.vertices[mesh.faces]  # (F,3,3)
    keep = (tri_v[:, :, 2] >= near_mm).all(axis=1)
    if cull_backfaces:
        n = np.cross(tri_v[:, 1] - tri_v[:, 0], tri_v[:, 2] - tri_v[:, 0])
        keep &= np.einsum("fi,fi->f", n, tri_v.sum(axis=1)) < 0
    face_idx = np.flatnonzero(keep)
    tv = tri_v[face_idx]
    z = tv[:, :, 2]
    uvw = tv @ K.T
    p = uvw[:, :, :2] / uvw[:, :, 2:3]
    # drop faces whose projection misses the image entirely (cheap early-out)
    on = (p[:, :, 0].max(1) >= 0) & (p[:, :, 0].min(1) <= W - 1) & (p[:, :, 1].max(1) >= 0)
    on &= p[:, :, 1].min(1) <= H - 1
    return face_idx[on], p[on], z[on]


def _depth_test(
    tri: np.ndarray, lam: np.ndarray, z: np.ndarray, pix: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(the fragments nearest the camera at each pixel (indices), every fragment's depth (M,) mm and
    perspective-correct barycentrics (M,3)) of fragments on faces ``tri`` with screen barycentrics ``lam`` at
    pixels ``pix``; ``z`` the faces' vertex depths."""
    # perspective-correct: 1/z is affine in screen space
    inv_z = lam / z[tri]  # (M,3)
    s = inv_z.sum(axis=1)
    depth = 1.0 / s
    bary = inv_z / s[:, None]
    order = np.lexsort((depth, pix))  # by pixel, then nearest first
    pix_sorted = pix[order]
    first = np.ones(len(order), dtype=bool)
    first[1:] = pix_sorted[1:] != pix_sorted[:-1]
    return order[first], depth, bary


def _pixel_normals(
    mesh: Mesh, faces: np.ndarray, bary: np.ndarray, x: np.ndarray, y: np.ndarray, K: np.ndarray
) -> np.ndarray:
    """Unit normals (M,3) at pixels (x, y) on ``faces``, interpolated from the vertex normals with ``bary`` and
    turned to face the camera; zeros when the mesh has no normals."""
    if mesh.normals is None:
        return np.zeros((len(faces), 3))
    nrm = np.einsum("mk,mkj->mj", bary, mesh.normals[mesh.faces[faces]])
    nrm /= np.maximum(_row_norm(nrm), 1e-12)
    # make normals face the camera (view ray = pixel direction)
    ray = np.stack([(x - K[0, 2]) / K[0, 0], (y - K[1, 2]) / K[1, 1], np.ones(len(faces))], 1)
    flip = np.einsum("mj,mj->m", nrm, ray) > 0
    nrm[flip] *= -1.0
    return nrm


def rasterize(
    mesh: Mesh,
    K: np.ndarray,
    size: tuple[int, int],
    object_id: int = 0,
    cull_backfaces: bool = True,
    near_mm: float = NEAR_MM,
) -> RasterBuffer:
    """Z-buffer rasterisation of ``mesh`` given in the CAMERA frame (mm) with intrinsics K (3,3) px.

    size = (W, H) px. Back faces (normal pointing away from the camera, judged on the true 3D face normal
    against the ray to the face) are culled when ``cull_backfaces``: correct for closed, outward-oriented
    meshes. Triangles with a vertex at z < ``near_mm`` are dropped. Returns a (sparse) `RasterBuffer`.
    """
    W, H = size
    if len(mesh.faces) == 0:
        return empty_buffer(size)
    K = np.asarray(K, dtype=np.float64)
    face_idx, p, z = _visible_faces(mesh, K, W, H, cull_backfaces, near_mm)
    tri, x, y, lam = _fragments(p, W, H)
    if len(tri) == 0:
        return empty_buffer(size)
    pix = y * W + x
    win, depth, bary = _depth_test(tri, lam, z, pix)
    faces_won = face_idx[tri[win]]
    nrm = _pixel_normals(mesh, faces_won, bary[win], x[win], y[win], K)
    return RasterBuffer(
        size=(W, H),
        px_index=pix[win],
        px_depth=depth[win],
        px_face=faces_won,
        px_bary=bary[win].astype(np.float32),
        px_normal=nrm.astype(np.float32),
        px_material=mesh.face_material[faces_won],
        px_object=np.full(len(win), object_id, dtype=np.int64),
    )


def composite(buffers: Sequence[RasterBuffer]) -> RasterBuffer:
    """Per-pixel nearest of several buffers of the same size (what one z-buffer over all meshes gives).

    Ties go to the earlier buffer.
    """
    if not buffers:
        raise ValueError("composite needs at least one buffer")
    size = buffers[0].size
    if any(b.size != size for b in buffers):
        raise ValueError(f"composite: buffer sizes differ: {[b.size for b in buffers]}")

    def cat(name: str) -> np.ndarray:
        return np.concatenate([getattr(b, name) for b in buffers])

    pix, depth = cat("px_index"), cat("px_depth")
    order = np.lexsort((depth, pix))  # stable: equal (pixel, depth) keep the buffers' order
    pix_sorted = pix[order]
    first = np.ones(len(order), dtype=bool)
    first[1:] = pix_sorted[1:] != pix_sorted[:-1]
    win = order[first]
    return RasterBuffer(
        size=size,
        px_index=pix[win],
        px_depth=depth[win],
        px_face=cat("px_face")[win],
        px_bary=cat("px_bary")[win],
        px_normal=cat("px_normal")[win],
        px_material=cat("px_material")[win],
        px_object=cat("px_object")[win],
    )


def pixel_rays(K: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(H,W,3) float32 rays ``K⁻¹ [u, v, 1]`` (z = 1) through every pixel centre of a (W, H) image."""
    W, H = size
    u = (np.arange(W, dtype=np.float32) - K[0, 2]) / K[0, 0]
    v = (np.arange(H, dtype=np.float32) - K[1, 2]) / K[1, 1]
    rays = np.empty((H, W, 3), dtype=np.float32)
    rays[:, :, 0] = u[None, :]
    rays[:, :, 1] = v[:, None]
    rays[:, :, 2] = 1.0
    return rays


# ----------------------------------------------------------------------------------------------- shading


@dataclass(frozen=True)
class Material:
    """Shading parameters (linear RGB in [0, 1]).

    albedo (3,) diffuse colour; specular (3,) Fresnel reflectance at normal incidence F0 (metals: tinted,
    high), also the peak of the (unnormalised) Blinn-Phong lobe; shininess its exponent; env strength of
    the environment reflection; roughness_env mixes the environment lookup between the mirror direction (0)
    and the normal (1).
    """

    albedo: tuple[float, float, float]
    specular: tuple[float, float, float]
    shininess: float
    env: float = 0.6
    roughness_env: float = 0.3


@dataclass(frozen=True)
class Light:
    """A point light near the camera (the endoscope's light guide) plus an ambient term.

    position_mm (3,) camera frame; color (3,) linear RGB; intensity scales the radiance at ``ref_mm``
    distance (inverse-square falloff); ambient (3,) constant term; env_top / env_bottom (3,) colours of the
    environment seen in reflections (tissue all around: reddish), blended by the reflected ray's y.
    """

    position_mm: tuple[float, float, float]
    color: tuple[float, float, float]
    intensity: float
    ref_mm: float
    ambient: tuple[float, float, float]
    env_top: tuple[float, float, float]
    env_bottom: tuple[float, float, float]


def shade(
    points_mm: np.ndarray, normals: np.ndarray, material_idx: np.ndarray, materials: Sequence[Material], light: Light
) -> np.ndarray:
    """Blinn-Phong metal shading with Schlick Fresnel and an environment reflection.

    points_mm (M,3) camera-frame surface points, normals (M,3) unit (facing the camera), material_idx (M,)
    indices into ``materials``. Returns linear RGB (M,3) float32, unclipped (tone-map afterwards).
    """
    P = points_mm.astype(np.float32)
    N = normals.astype(np.float32)
    Vd = -P / np.maximum(_row_norm(P), 1e-6)
    L = np.asarray(light.position_mm, dtype=np.float32) - P
    dist = np.maximum(_row_norm(L), 1e-3)
    L /= dist
    Hh = L + Vd
    Hh /= np.maximum(_row_norm(Hh), 1e-6)
    ndl = np.clip((N * L).sum(1, keepdims=True), 0.0, 1.0)
    ndh = np.clip((N * Hh).sum(1, keepdims=True), 0.0, 1.0)
    ndv = np.clip((N * Vd).sum(1, keepdims=True), 0.0, 1.0)
    falloff = light.intensity * (light.ref_mm / dist) ** 2
    lc = np.asarray(light.color, dtype=np.float32)

    albedo = np.array([m.albedo for m in materials], dtype=np.float32)[material_idx]
    F0 = np.array([m.specular for m in materials], dtype=np.float32)[material_idx]
    shin = np.array([m.shininess for m in materials], dtype=np.float32)[material_idx][:, None]
    env_k = np.array([m.env for m in materials], dtype=np.float32)[material_idx][:, None]
    rough = np.array([m.roughness_env for m in materials], dtype=np.float32)[material_idx][:, None]

    fresnel = F0 + (1.0 - F0) * (1.0 - ndv) ** 5
    spec = fresnel * ndh**shin * ndl  # peak = F0: the material's `specular` sets the highlight's energy
    diffuse = albedo * ndl
    # environment: reflected ray blended towards the normal for rough surfaces
    Rr = 2.0 * (N * Vd).sum(1, keepdims=True) * N - Vd
    Rr = (1.0 - rough) * Rr + rough * N
    Rr /= np.maximum(_row_norm(Rr), 1e-6)
    wy = 0.5 + 0.5 * Rr[:, 1:2]  # y down: 1 = looking down the scene
    env = (1.0 - wy) * np.asarray(light.env_top, np.float32) + wy * np.asarray(light.env_bottom, np.float32)
    env = env * (0.6 + 0.4 * np.clip(-Rr[:, 2:3], 0.0, 1.0))  # towards the camera: brighter (lit tissue)
    rgb = (
        lc * falloff * (diffuse + spec)
        + env_k * fresnel * env * np.sqrt(falloff)
        + albedo * np.asarray(light.ambient, np.float32)
    )
    return rgb.astype(np.float32)


def tone_map(rgb_linear: np.ndarray, exposure: float = 1.0, gamma: float = 2.2) -> np.ndarray:
    """Linear RGB (...,3) -> display RGB in [0, 1] float32: exposure, soft shoulder, gamma."""
    x = np.maximum(rgb_linear * np.float32(exposure), 0.0)
    x = x / (1.0 + 0.25 * x)  # gentle Reinhard shoulder keeps highlights from clipping hard
    x = np.clip(x * np.float32(1.25), 0.0, 1.0).astype(np.float32)
    return cv2.pow(x, 1.0 / gamma)


def to_uint8_bgr(rgb01: np.ndarray) -> np.ndarray:
    """RGB (H,W,3) float in [0, 1] -> BGR uint8 (H,W,3) for cv2.imwrite."""
    return cv2.cvtColor(np.clip(rgb01 * 255.0 + 0.5, 0, 255).astype(np.uint8), cv2.COLOR_RGB2BGR)


# ------------------------------------------------------------------------------------- procedural tissue


def fractal_noise(
    rng: np.random.Generator, shape: tuple[int, int], base_cells: int = 3, octaves: int = 5, persistence: float = 0.55
) -> np.ndarray:
    """Multi-scale value noise (H,W) float32 with zero mean and unit std.

    Octave k is a (base_cells·2^k)-cell random grid upsampled bicubically; amplitudes fall by
    ``persistence`` per octave. ``shape`` = (H, W) px.
    """
    H, W = shape
    out = np.zeros((H, W), dtype=np.float32)
    amp = 1.0
    for k in range(octaves):
        gh = max(2, int(round(base_cells * 2**k * H / max(H, W))) + 1)
        gw = max(2, int(base_cells * 2**k) + 1)
        grid = rng.standard_normal((gh, gw)).astype(np.float32)
        out += np.float32(amp) * cv2.resize(grid, (W, H), interpolation=cv2.INTER_CUBIC)
        amp *= persistence
    out -= out.mean()
    return out / max(float(out.std()), 1e-6)


def _vessels(rng: np.random.Generator, shape: tuple[int, int], n: int) -> np.ndarray:
    """(H,W) float32 in [0,1]: ``n`` meandering, branching blood vessels drawn anti-aliased."""
    H, W = shape
    canvas = np.zeros((H, W), dtype=np.uint8)
    for _ in range(n):
        p = rng.uniform([0.0, 0.0], [W, H])
        ang = rng.uniform(0, 2 * np.pi)
        width = int(rng.integers(1, 4))
        for _branch in range(int(rng.integers(1, 4))):
            pts = [p.copy()]
            q, a = p.copy(), ang
            for _step in range(int(rng.integers(15, 45))):
                a += rng.normal(0.0, 0.25)
                q = q + rng.uniform(4.0, 12.0) * np.array([np.cos(a), np.sin(a)]) * max(H, W) / 480
                pts.append(q.copy())
            poly = np.round(np.array(pts) * 16).astype(np.int32).reshape(-1, 1, 2)
            cv2.polylines(canvas, [poly], False, 255, thickness=width, lineType=cv2.LINE_AA, shift=4)
            p = pts[int(rng.integers(0, len(pts)))]
            ang = ang + rng.choice([-1.0, 1.0]) * rng.uniform(0.4, 1.2)
            width = max(1, width - 1)
    return cv2.GaussianBlur(canvas, (0, 0), 0.8).astype(np.float32) / 255.0


def tissue_albedo(rng: np.random.Generator, shape: tuple[int, int], n_vessels: int = 6) -> np.ndarray:
    """Procedural tissue albedo (H,W,3) float32 linear RGB: pink/red mucosa, pale fat patches, vessels."""
    base = fractal_noise(rng, shape, base_cells=3, octaves=6)
    fat = fractal_noise(rng, shape, base_cells=2, octaves=4)
    fine = fractal_noise(rng, shape, base_cells=24, octaves=2)
    pink = np.array(rng.uniform([0.70, 0.26, 0.24], [0.85, 0.40, 0.38]), dtype=np.float32)
    red = np.array(rng.uniform([0.45, 0.06, 0.06], [0.62, 0.14, 0.13]), dtype=np.float32)
    yellow = np.array(rng.uniform([0.78, 0.55, 0.30], [0.90, 0.70, 0.45]), dtype=np.float32)
    vessel_c = np.array(rng.uniform([0.25, 0.02, 0.05], [0.40, 0.06, 0.12]), dtype=np.float32)
    w_red = np.clip(0.5 + 0.3 * base + 0.08 * fine, 0, 1)[..., None]
    alb = (1 - w_red) * pink + w_red * red
    w_fat = np.clip((fat - rng.uniform(0.6, 1.6)) * 1.5, 0, 1)[..., None]
    alb = (1 - w_fat) * alb + w_fat * yellow
    ves = _vessels(rng, shape, n_vessels)[..., None] * np.float32(rng.uniform(0.5, 0.9))
    return ((1 - ves) * alb + ves * vessel_c).astype(np.float32)


def render_tissue(
    rng: np.random.Generator, K: np.ndarray, size: tuple[int, int], z_mm: float, light: Light, scale: int = 2
) -> np.ndarray:
    """Shaded tissue background (H,W,3) float32 linear RGB for a (W, H) image.

    The tissue is a bumpy surface around depth ``z_mm`` (mm) lit by ``light``: Lambert on the albedo of
    `tissue_albedo`, plus sharp wet specular spots from a fine bump field (Blinn-Phong). Computed at
    1/``scale`` resolution and upsampled.
    """
    W, H = size
    h, w = H // scale, W // scale
    Ks = np.array(K, dtype=np.float64)
    Ks[:2] /= scale
    Ks[:2, 2] += (1.0 / scale - 1.0) / 2.0  # keep pixel centres aligned (u = i convention)
    albedo = tissue_albedo(rng, (h, w), n_vessels=int(rng.integers(3, 10)))
    height = np.float32(z_mm * rng.uniform(0.05, 0.2)) * fractal_noise(rng, (h, w), base_cells=2, octaves=3)
    bumps = np.float32(rng.uniform(0.15, 0.5)) * fractal_noise(rng, (h, w), base_cells=30, octaves=2, persistence=0.5)
    tilt = rng.normal(0.0, 0.25, size=2)
    rays = pixel_rays(Ks, (w, h))
    z = np.float32(z_mm) * (1.0 + np.float32(tilt[0]) * rays[..., 0] + np.float32(tilt[1]) * rays[..., 1])
    z = np.maximum(z + height, np.float32(0.3 * z_mm))
    mm_per_px = z / np.float32(Ks[0, 0])
    surf = z + bumps
    gy, gx = np.gradient(surf)
    n = np.stack([gx / mm_per_px, gy / mm_per_px, -np.ones_like(z)], axis=-1)  # faces the camera
    n /= _row_norm(n)
    P = (rays * z[..., None]).reshape(-1, 3)
    N = n.reshape(-1, 3)
    L = np.asarray(light.position_mm, np.float32) - P
    dist = _row_norm(L)
    L /= dist
    V = -P / _row_norm(P)
    Hh = L + V
    Hh /= _row_norm(Hh)
    fall = np.float32(light.intensity) * (np.float32(light.ref_mm) / dist) ** 2
    ndl = np.clip((N * L).sum(1, keepdims=True), 0.0, 1.0)
    ndh = np.clip((N * Hh).sum(1, keepdims=True), 0.0, 1.0)
    shin = np.float32(rng.uniform(80, 300))
    wet = np.float32(rng.uniform(0.15, 0.6))
    lc = np.asarray(light.color, np.float32)
    alb = albedo.reshape(-1, 3)
    out = lc * fall * (alb * ndl + wet * ndh**shin) + alb * np.asarray(light.ambient, np.float32)
    return cv2.resize(out.reshape(h, w, 3).astype(np.float32), (W, H), interpolation=cv2.INTER_LINEAR)
