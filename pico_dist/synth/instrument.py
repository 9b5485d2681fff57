"""Procedural surgical instruments (trimesh) for the synthetic SurgRIPE generator.

Each tool is a rigid **joint** (the wrist: clevis + pin + two jaws at a fixed opening) and a **shaft**
(rendered, never part of the joint, of ``joint.npy`` or of the mask).

Model frame of the joint (mm): origin at the wrist (pitch) pivot, inside the knuckle; ``+z`` distal (along
the closed jaws), ``x`` the pitch axis of the knuckle and the direction in which the jaws open, ``y`` the
jaw pin axis. The joint is scaled so that the bounding-box diagonal of its 30000 sampled surface points
equals ``OFFICIAL_DIAMETER_MM[tool]``.

Shaft frame (mm): the same origin, ``+z`` distal; the shaft occupies ``z < 0`` (a metal collar then a dark
tube of 8 mm diameter). At zero articulation the joint frame equals the shaft frame; a pose is
``R_joint = R_shaft @ R_articulation`` about the shared origin.

- LND (large needle driver): broad, flat, straight jaws; the upper (+x) one thicker and serrated, the lower smooth.
- MBF (Maryland bipolar forceps): slender jaws curved sideways (towards +y), with different serrations.

Neither joint is symmetric (`JointDesign`): the pivot pin has a head on the +y side only, a cable pulley sits on
the +x end of the knuckle, a cable guide on the -y prong, and the two jaws differ. Rotating ``joint.npy`` by 30°
or more about any axis moves its points by at least 0.25 mm on average (`pico_dist.geometry.symmetry`).
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import trimesh

from pico_dist.constants import OFFICIAL_DIAMETER_MM
from pico_dist.synth.render import Mesh, concatenate

#: Material indices of the instrument parts (the generator's material table follows them).
MAT_CLEVIS, MAT_JAW, MAT_PIN, MAT_SHAFT, MAT_COLLAR = 0, 1, 2, 3, 4

JOINT_POINTS = 30000
SHAFT_RADIUS_MM = 4.0
SHAFT_LENGTH_MM = 360.0

SUPPORTED_TOOLS = ("LND", "MBF")


@dataclass(frozen=True)
class JawSpec:
    """Design of one jaw (design units ≈ mm before the final scaling).

    length jaw length from the pin; width_root/width_tip (y) and thick_root/thick_tip (x) the cross-section;
    curve sideways (+y) offset of the tip; opening_deg full angle between the two jaws; ridges number of
    serration ridges along the jaw (0 = smooth), ridge_depth their depth.
    """

    length: float
    width_root: float
    width_tip: float
    thick_root: float
    thick_tip: float
    curve: float
    opening_deg: float
    ridges: int
    ridge_depth: float


@dataclass(frozen=True)
class JointDesign:
    """The asymmetric parts of one tool's joint (design units ≈ mm), which real instruments have too.

    upper / lower: the jaw on the +x / -x side (different serrations and thickness, as on real needle drivers and
    Maryland forceps); pin_head_radius/pin_head_thick: the head of the pivot pin, on the +y side of the clevis only
    (the -y end is flush); pulley_radius/pulley_thick: the cable pulley on the +x end of the wrist knuckle
    (larger than the knuckle); guide: a cable guide (a block) on the outer face of the -y clevis prong; half_x: half
    the clevis thickness along x (the fork is flatter than it is wide, so no rotation about z maps it onto itself).
    """

    upper: JawSpec
    lower: JawSpec
    pin_head_radius: float
    pin_head_thick: float
    pulley_radius: float
    pulley_thick: float
    guide: tuple[tuple[float, float, float], tuple[float, float, float]]
    half_x: float = 1.7


_MBF_UPPER_JAW = JawSpec(12.5, 1.9, 0.9, 1.05, 0.55, 2.2, 20.0, 22, 0.06)

JOINT_DESIGNS: dict[str, JointDesign] = {
    # LND: straight flat jaws; the upper one thicker with coarse ridges and opened further, the lower one thinner
    # and smooth.
    "LND": JointDesign(
        upper=JawSpec(9.5, 3.8, 2.8, 1.9, 1.1, 0.0, 14.0, 16, 0.15),
        lower=JawSpec(7.0, 3.8, 3.0, 0.9, 0.6, 0.0, 4.0, 0, 0.0),
        pin_head_radius=2.2,
        pin_head_thick=1.1,
        pulley_radius=2.7,
        pulley_thick=1.4,
        guide=((-1.8, -3.4, 0.2), (0.8, -2.5, 3.6)),
        half_x=1.4,
    ),
    # MBF: slender jaws curved towards +y; fine ridges on the upper jaw, coarser and fewer on the thinner lower one.
    "MBF": JointDesign(
        upper=_MBF_UPPER_JAW,
        lower=JawSpec(9.5, 1.9, 1.1, 0.75, 0.45, 1.3, 6.0, 9, 0.1),
        pin_head_radius=2.2,
        pin_head_thick=1.1,
        pulley_radius=2.7,
        pulley_thick=1.4,
        guide=((-1.8, -3.4, 0.2), (0.8, -2.5, 3.6)),
        half_x=1.4,
    ),
}


@dataclass(frozen=True)
class InstrumentModel:
    """One procedural instrument.

    joint (trimesh, model frame mm: the outer surface, a watertight union of the parts), joint_mesh /
    shaft_mesh (render meshes, model / shaft frame mm, with
    per-face materials `MAT_*`), joint_points (N,3) float64 mm sampled on the joint surface (joint.npy),
    diameter_mm bbox diagonal of joint_points, scale the factor applied to the design units.
    """

    tool: str
    joint: trimesh.Trimesh
    joint_mesh: Mesh
    shaft_mesh: Mesh
    joint_points: np.ndarray
    diameter_mm: float
    scale: float


# --------------------------------------------------------------------------------------------- primitives


def loft(
    centers: np.ndarray, half_x: np.ndarray, half_y: np.ndarray, n_around: int = 20, exponent: float = 4.0
) -> trimesh.Trimesh:
    """Closed tube through cross-sections perpendicular to z.

    centers (S,3) section centres, half_x/half_y (S,) half extents of the superellipse section
    ``|x/a|^e + |y/b|^e = 1`` (e = ``exponent``; 2 = ellipse, larger = rounded rectangle). Both ends are
    capped with a fan. Returns an outward-oriented trimesh.
    """
    centers = np.asarray(centers, dtype=np.float64)
    S = len(centers)
    if S < 2:
        raise ValueError("loft needs at least two sections")
    phi = np.linspace(0.0, 2.0 * np.pi, n_around, endpoint=False)
    c, s = np.cos(phi), np.sin(phi)
    ex = 2.0 / exponent
    ux = np.sign(c) * np.abs(c) ** ex
    uy = np.sign(s) * np.abs(s) ** ex
    ring = np.stack(
        [
            centers[:, None, 0] + half_x[:, None] * ux[None],
            centers[:, None, 1] + half_y[:, None] * uy[None],
            np.broadcast_to(centers[:, None, 2], (S, n_around)),
        ],
        axis=-1,
    ).reshape(-1, 3)
    verts = np.vstack([ring, centers[0], centers[-1]])
    i = np.arange(S - 1)[:, None] * n_around
    j = np.arange(n_around)[None, :]
    a, b = i + j, i + (j + 1) % n_around
    side = np.concatenate(
        [
            np.stack([a, b, b + n_around], -1).reshape(-1, 3),
            np.stack([a, b + n_around, a + n_around], -1).reshape(-1, 3),
        ]
    )
    start, end = S * n_around, S * n_around + 1
    jj = np.arange(n_around)
    cap0 = np.stack([np.full(n_around, start), (jj + 1) % n_around, jj], -1)
    last = (S - 1) * n_around
    cap1 = np.stack([np.full(n_around, end), last + jj, last + (jj + 1) % n_around], -1)
    mesh = trimesh.Trimesh(verts, np.vstack([side, cap0, cap1]), process=True)
    mesh.fix_normals()
    return mesh


def _cylinder(radius: float, length: float, axis: str, center: tuple[float, float, float]) -> trimesh.Trimesh:
    """Cylinder of ``radius`` and ``length`` along ``axis`` ('x', 'y' or 'z') centred at ``center``."""
    T = np.eye(4)
    if axis == "x":
        T[:3, :3] = trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0])[:3, :3]
    elif axis == "y":
        T[:3, :3] = trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0])[:3, :3]
    elif axis != "z":
        raise ValueError(f"axis must be x, y or z, got {axis!r}")
    T[:3, 3] = center
    return trimesh.creation.cylinder(radius=radius, height=length, sections=28, transform=T)


def _box(lo: tuple[float, float, float], hi: tuple[float, float, float]) -> trimesh.Trimesh:
    """Axis-aligned box between corners lo and hi."""
    lo_a, hi_a = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    return trimesh.creation.box(
        extents=hi_a - lo_a, transform=trimesh.transformations.translation_matrix((lo_a + hi_a) / 2)
    )


# ---------------------------------------------------------------------------------------------- the joint


def _jaw(spec: JawSpec, z_pin: float, side: int) -> trimesh.Trimesh:
    """One jaw (side +1: towards +x, -1: towards -x), hinged on the pin at (0, 0, z_pin), opened by half
    the opening angle."""
    n = 90 if spec.ridges else 40
    s = np.linspace(0.0, 1.0, n)
    # rounded tip: the last 8 % of the length closes like a quarter ellipse
    tip = np.clip((s - 0.92) / 0.08, 0.0, 1.0)
    round_tip = np.sqrt(np.clip(1.0 - tip**2, 0.0, 1.0)) * 0.85 + 0.15
    thick = (spec.thick_root + (spec.thick_tip - spec.thick_root) * s) * round_tip
    width = (spec.width_root + (spec.width_tip - spec.width_root) * s) * round_tip
    if spec.ridges:
        ridge = spec.ridge_depth * np.abs(np.sin(np.pi * spec.ridges * s)) * (s > 0.12) * (s < 0.92)
        thick = thick + ridge
    z = z_pin - 0.6 + (spec.length + 0.6) * s
    y = spec.curve * s**2
    x = side * (thick / 2.0 + 0.05)
    jaw = loft(np.stack([x, y, z], axis=1), thick / 2.0, width / 2.0, n_around=18, exponent=4.0)
    R = trimesh.transformations.rotation_matrix(side * np.radians(spec.opening_deg / 2.0), [0, 1, 0], [0, 0, z_pin])
    jaw.apply_transform(R)
    return jaw


def _joint_parts(tool: str) -> list[tuple[trimesh.Trimesh, int]]:
    """(part, material) pairs of the unscaled joint of ``tool``."""
    if tool not in JOINT_DESIGNS:
        raise ValueError(f"no procedural instrument for tool {tool!r}; supported: {list(SUPPORTED_TOOLS)}")
    design = JOINT_DESIGNS[tool]
    r_knuckle, half_w, prong_t, hx = 2.4, 2.5, 0.8, design.half_x
    z_pin = 4.2 if tool == "LND" else 4.6
    parts: list[tuple[trimesh.Trimesh, int]] = [
        (_cylinder(r_knuckle, 2 * hx + 0.8, "x", (0.0, 0.0, 0.0)), MAT_CLEVIS),
        (_box((-hx, -half_w, 0.0), (hx, half_w, 1.6)), MAT_CLEVIS),
    ]
    for side in (-1.0, 1.0):  # the two prongs of the clevis fork, with round ends around the pin
        y0, y1 = sorted((side * (half_w - prong_t), side * half_w))
        parts.append((_box((-hx, y0, 0.8), (hx, y1, z_pin)), MAT_CLEVIS))
        parts.append((_cylinder(hx, y1 - y0, "y", (0.0, (y0 + y1) / 2, z_pin)), MAT_CLEVIS))
    # pivot pin: flush on the -y side, a head on the +y side
    parts.append((_cylinder(0.75, 2 * half_w, "y", (0.0, 0.0, z_pin)), MAT_PIN))
    head_y = half_w + design.pin_head_thick / 2
    parts.append((_cylinder(design.pin_head_radius, design.pin_head_thick, "y", (0.0, head_y, z_pin)), MAT_PIN))
    # cable pulley on the +x end of the knuckle, and a cable guide on the -y prong
    pulley_x = hx + 0.4 - design.pulley_thick / 2
    parts.append((_cylinder(design.pulley_radius, design.pulley_thick, "x", (pulley_x, 0.0, 0.0)), MAT_PIN))
    parts.append((_box(*design.guide), MAT_CLEVIS))
    hub_w = 2 * (half_w - prong_t) - 0.1
    parts.append((_cylinder(1.5, hub_w, "y", (0.0, 0.0, z_pin)), MAT_JAW))
    parts += [(_jaw(design.upper, z_pin, 1), MAT_JAW), (_jaw(design.lower, z_pin, -1), MAT_JAW)]
    return parts


def sample_surface(mesh: trimesh.Trimesh, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n,3) float64 points uniformly (area-weighted) on the surface of ``mesh``, reproducible from ``rng``."""
    tris = np.asarray(mesh.triangles, dtype=np.float64)
    area = np.asarray(mesh.area_faces, dtype=np.float64)
    face = rng.choice(len(tris), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    flip = r1 + r2 > 1.0
    r1, r2 = np.where(flip, 1.0 - r1, r1), np.where(flip, 1.0 - r2, r2)
    a, b, c = tris[face, 0], tris[face, 1], tris[face, 2]
    return a + r1[:, None] * (b - a) + r2[:, None] * (c - a)


def bbox_diameter(points: np.ndarray) -> float:
    """Axis-aligned bounding-box diagonal (mm) of points (N,3) — the official model 'diameter'."""
    points = np.asarray(points)
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))


def _shaft(gap_mm: float) -> Mesh:
    """Render mesh of the shaft in the shaft frame: metal collar from z = -gap, then the dark tube."""
    collar_len = 6.0
    zc = -gap_mm - np.linspace(0.0, collar_len, 5)
    rc = 2.7 + (SHAFT_RADIUS_MM - 2.7) * np.sin(np.linspace(0.0, np.pi / 2, 5))
    collar = loft(np.stack([0 * zc, 0 * zc, zc], 1), rc, rc, n_around=32, exponent=2.0)
    zb = -gap_mm - collar_len - np.linspace(0.0, SHAFT_LENGTH_MM - collar_len, 16)
    rb = np.full(len(zb), SHAFT_RADIUS_MM)
    body = loft(np.stack([0 * zb, 0 * zb, zb], 1), rb, rb, n_around=32, exponent=2.0)
    return concatenate([Mesh.from_trimesh(collar, MAT_COLLAR), Mesh.from_trimesh(body, MAT_SHAFT)])


def _tool_seed(tool: str) -> int:
    """A stable (process-independent) integer for ``tool``."""
    return zlib.crc32(tool.encode("utf-8"))


@lru_cache(maxsize=8)
def build_instrument(tool: str, n_points: int = JOINT_POINTS) -> InstrumentModel:
    """The procedural instrument of ``tool`` ('LND' or 'MBF'), deterministic (cached per process).

    Raises ValueError for an unknown tool.
    """
    parts = _joint_parts(tool)
    # The render mesh keeps the parts (and their materials; the z-buffer hides inner faces); the joint's points
    # lie on the outer surface only: the boolean union of the parts (manifold3d).
    render = trimesh.util.concatenate([p for p, _ in parts])
    assert isinstance(render, trimesh.Trimesh)  # meshes concatenate to a mesh (trimesh types it as any Geometry)
    materials = np.concatenate([np.full(len(p.faces), m, dtype=np.int64) for p, m in parts])
    joint = trimesh.boolean.union([p for p, _ in parts], engine="manifold")
    rng = np.random.default_rng(np.random.SeedSequence([_tool_seed(tool), 1]))
    points = sample_surface(joint, n_points, rng)
    scale = OFFICIAL_DIAMETER_MM[tool] / bbox_diameter(points)
    joint.apply_scale(scale)
    render.apply_scale(scale)
    points = points * scale
    gap = float(-joint.vertices[:, 2].min()) + 0.3
    return InstrumentModel(
        tool=tool,
        joint=joint,
        joint_mesh=Mesh.from_trimesh(render, materials),
        shaft_mesh=_shaft(gap),
        joint_points=points,
        diameter_mm=bbox_diameter(points),
        scale=float(scale),
    )


def cylinder_mesh(radius_mm: float, length_mm: float, material: int, n_around: int = 32) -> Mesh:
    """Render mesh of a capped cylinder along z, centred at the origin (e.g. another instrument's shaft)."""
    if radius_mm <= 0 or length_mm <= 0:
        raise ValueError(f"cylinder needs positive radius and length, got {radius_mm}, {length_mm}")
    z = np.linspace(-length_mm / 2, length_mm / 2, 9)
    r = np.full(len(z), float(radius_mm))
    return Mesh.from_trimesh(loft(np.stack([0 * z, 0 * z, z], 1), r, r, n_around, 2.0), material)
