"""Synthetic SurgRIPE generator: procedural instruments rendered on procedural tissue, in the real layout.

```
<out>/<TOOL>/<SPLIT>/image/<i>.png   RGB 960x540 (cv2.imwrite: BGR on disk, as any PNG)
                     mask/<i>.png    uint8 0/255, the VISIBLE pixels of the joint
                     pose/<i>.npy    (3,4) float64 [R|t], t mm, x_cam = R x_model + t
                     depth/<i>.npy   (540,960) float32 mm, depth of the joint rendered alone, 0 = background
                     config.yaml     cam.camera_matrix (official K), cam.dist_coeff null, dataset.3d_model
                     joint.npy       (30000,3) float64 mm, points on the joint surface (model frame)
```
Every frame draws from its own generator ``default_rng(SeedSequence([seed, crc32(tool), crc32(split), i]))``,
so the output is byte-identical for a seed whatever the number of workers.

Scene: the joint fully inside the image, covering >= 300 px; the shaft (8 mm, 360 mm) runs from the wrist to
an image border (it comes from a trocar beside the camera); the pose follows a prior (`pico_dist.synth.poses`:
``surgripe``, a fixed port as in the challenge, by default; or ``wide``). TEST_OCC adds
one occluder in front of the joint (another instrument's shaft, a tissue flap or a blood pool) so that
40-80 % of the joint's pixels stay visible (visible = mask pixels / pixels of the joint rendered alone).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import time
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from types import MappingProxyType

import cv2
import numpy as np
import yaml
from tqdm import tqdm

from pico_dist.constants import SPLITS, official_K
from pico_dist.synth.instrument import (
    MAT_CLEVIS,
    MAT_COLLAR,
    MAT_JAW,
    MAT_PIN,
    MAT_SHAFT,
    SUPPORTED_TOOLS,
    InstrumentModel,
    build_instrument,
    cylinder_mesh,
)
from pico_dist.synth.poses import POSE_PRIORS, SIZE, PoseRejected, frame_from_z, prior_ranges, sample_pose
from pico_dist.synth.render import (
    Light,
    Material,
    Mesh,
    RasterBuffer,
    composite,
    fractal_noise,
    rasterize,
    render_tissue,
    shade,
    to_uint8_bgr,
    tone_map,
)

DEFAULT_COUNTS: Mapping[str, int] = MappingProxyType({"TRAIN": 20, "TEST": 8, "TEST_OCC": 8})
OCCLUDED_SPLITS = frozenset({"TEST_OCC"})

MIN_JOINT_PX = 300
MIN_UNOCCLUDED_VISIBLE = 0.97  # the own shaft may hide at most 3 % of the joint
VISIBLE_RANGE_OCC = (0.42, 0.78)  # TEST_OCC: visible fraction (strictly inside the promised 0.4-0.8)

OBJ_JOINT, OBJ_SHAFT, OBJ_OCCLUDER = 0, 1, 2
MAT_OCCLUDER = 5


@dataclass
class Frame:
    """One rendered sample.

    image_bgr (H,W,3) uint8; mask (H,W) uint8 0/255 visible joint; pose (3,4) float64 [R|t] mm;
    depth (H,W) float32 mm of the joint alone (0 = background); info: visible fraction, occluder kind,
    number of rejected poses.
    """

    image_bgr: np.ndarray
    mask: np.ndarray
    pose: np.ndarray
    depth: np.ndarray
    info: dict = field(default_factory=dict)


# ------------------------------------------------------------------------------------------------- seeds


def _crc(name: str) -> int:
    return zlib.crc32(name.encode("utf-8"))


def frame_rng(seed: int, tool: str, split: str, index: int) -> np.random.Generator:
    """The generator of frame ``index`` of ``tool``/``split`` (independent of process and order)."""
    if seed < 0 or index < 0:
        raise ValueError(f"seed and index must be >= 0, got seed={seed}, index={index}")
    return np.random.default_rng(np.random.SeedSequence([int(seed), _crc(tool), _crc(split), int(index)]))


# --------------------------------------------------------------------------------------------- materials


def _materials(rng: np.random.Generator, tool: str) -> list[Material]:
    """Per-frame jittered material table indexed by the `MAT_*` constants (+ the occluder's)."""

    def j(x: float, lo: float = 0.85, hi: float = 1.15) -> float:
        return float(x * rng.uniform(lo, hi))

    steel = rng.uniform(0.55, 0.85)
    tint = (1.0, 1.0, 1.02) if tool == "LND" else (1.03, 1.0, 0.95)
    clevis = Material(
        albedo=tuple(j(0.14) * c for c in tint),
        specular=tuple(steel * c for c in tint),
        shininess=j(40.0, 0.4, 2.0),
        env=j(0.7),
        roughness_env=j(0.25),
    )
    jaw = Material(
        albedo=(j(0.12),) * 3,
        specular=(j(steel * 0.8),) * 3,
        shininess=j(25.0, 0.5, 2.0),
        env=j(0.6),
        roughness_env=j(0.4),
    )
    pin = Material(albedo=(j(0.15),) * 3, specular=(j(0.9),) * 3, shininess=j(90.0, 0.6, 1.6), env=0.9)
    dark = rng.uniform(0.02, 0.06)
    shaft = Material(albedo=(dark, dark, dark * 1.1), specular=(0.06, 0.06, 0.06), shininess=j(15.0, 0.6, 1.6), env=0.4)
    collar = Material(albedo=clevis.albedo, specular=clevis.specular, shininess=clevis.shininess, env=clevis.env)
    if rng.random() < 0.5:  # another instrument: metal or dark shaft
        occ = Material(albedo=(j(0.14),) * 3, specular=(j(0.7),) * 3, shininess=j(40.0, 0.5, 2.0), env=0.7)
    else:
        occ = Material(albedo=(dark * 1.3,) * 3, specular=(0.06,) * 3, shininess=j(15.0), env=0.4)
    table = {MAT_CLEVIS: clevis, MAT_JAW: jaw, MAT_PIN: pin, MAT_SHAFT: shaft, MAT_COLLAR: collar, MAT_OCCLUDER: occ}
    return [table[i] for i in range(len(table))]


def _light(rng: np.random.Generator, z_ref: float) -> Light:
    """Endoscope light near the camera, exposure referenced at the joint's depth ``z_ref`` mm."""
    warm = rng.uniform(0.85, 1.0)
    return Light(
        position_mm=tuple(rng.uniform([-12.0, -12.0, -4.0], [12.0, 12.0, 0.0])),
        color=(1.0, float(rng.uniform(0.9, 1.0)), float(warm)),
        intensity=float(rng.uniform(0.7, 1.3)),
        ref_mm=float(z_ref),
        ambient=tuple(rng.uniform([0.03, 0.015, 0.015], [0.08, 0.04, 0.04])),
        env_top=tuple(rng.uniform([0.25, 0.06, 0.06], [0.45, 0.15, 0.15])),
        env_bottom=tuple(rng.uniform([0.5, 0.18, 0.16], [0.8, 0.35, 0.3])),
    )


# --------------------------------------------------------------------------------------------- occluders


def _blob_radius(phi: np.ndarray, R: float, harm: np.ndarray) -> np.ndarray:
    """Radius (px) of a star-shaped blob at angles phi: ``R (1 + Σ a_k cos(k φ + p_k))``, harm (n,3) = k, a, p."""
    r = np.ones_like(phi)
    for k, a, p in harm:
        r += a * np.cos(k * phi + p)
    return R * np.maximum(r, 0.2)


def _blob_occluder(rng: np.random.Generator, joint_px: np.ndarray, target: float) -> tuple[np.ndarray, np.ndarray]:
    """A blob polygon (P,2) px and its centre (2,) covering about ``target`` of the joint pixels (N,2)."""
    c = joint_px.mean(axis=0)
    extent = float(np.ptp(joint_px, axis=0).max()) + 1.0
    R = rng.uniform(0.3, 0.8) * extent
    n_h = int(rng.integers(2, 6))
    harm = np.stack([np.arange(2, 2 + n_h), rng.uniform(0.03, 0.18, n_h), rng.uniform(0, 2 * np.pi, n_h)], 1)
    ang = rng.uniform(0, 2 * np.pi)
    direction = np.array([np.cos(ang), np.sin(ang)])
    best, best_s = np.inf, 0.0
    for s in np.linspace(0.0, extent + 1.5 * R, 60):
        q = joint_px - (c + s * direction)
        cov = np.mean(np.hypot(q[:, 0], q[:, 1]) <= _blob_radius(np.arctan2(q[:, 1], q[:, 0]), R, harm))
        if abs(cov - target) < best:
            best, best_s = abs(cov - target), s
    centre = c + best_s * direction
    phi = np.linspace(0, 2 * np.pi, 160, endpoint=False)
    r = _blob_radius(phi, R, harm)
    poly = centre + np.stack([r * np.cos(phi), r * np.sin(phi)], 1)
    return poly, centre


def _fill(poly: np.ndarray) -> np.ndarray:
    """(H,W) bool mask of polygon poly (P,2) px (pixel centres at integers)."""
    W, H = SIZE
    m = np.zeros((H, W), dtype=np.uint8)
    cv2.fillPoly(m, [np.round(poly * 16).astype(np.int32).reshape(-1, 1, 2)], 1, lineType=cv2.LINE_8, shift=4)
    return m.astype(bool)


def _shaft_occluder(
    rng: np.random.Generator, K: np.ndarray, joint_px: np.ndarray, z_min_joint: float, target: float
) -> Mesh | None:
    """Another instrument's shaft crossing in front of the joint: a camera-frame Mesh, or None when the
    joint is too close to the camera for one to fit in front. Aimed to cover about ``target``."""
    theta = rng.uniform(0, np.pi)
    a = np.array([np.cos(theta), np.sin(theta)])
    nrm = np.array([-a[1], a[0]])
    c = joint_px.mean(axis=0)
    p = (joint_px - c) @ nrm
    extent = float(np.ptp(p)) + 1.0
    r = rng.uniform(2.5, 5.0)
    f = float(np.sqrt(K[0, 0] * K[1, 1]))
    tilt = rng.uniform(-0.1, 0.1)
    z_max = z_min_joint - r - 4.0
    z_lo = 12.0 + r
    if z_max < z_lo:
        return None
    z_o = float(np.clip(f * 2 * r / (rng.uniform(0.3, 0.75) * extent), z_lo, z_max))
    w = f * 2 * r / z_o
    ss = np.linspace(p.min() - w / 2, p.max() + w / 2, 121)
    cov = np.array([np.mean(np.abs(p - s) <= w / 2) for s in ss])
    s = ss[int(np.argmin(np.abs(cov - target)))]
    uv = c + s * nrm
    Q = z_o * np.linalg.solve(K, np.array([uv[0], uv[1], 1.0]))
    D = np.array([a[0] / K[0, 0], a[1] / K[1, 1], 0.0])
    D /= np.linalg.norm(D)
    D = D + np.array([0.0, 0.0, tilt])
    D /= np.linalg.norm(D)
    mesh = cylinder_mesh(r, 3.0 * z_o, MAT_OCCLUDER)
    return mesh.transformed(frame_from_z(D), Q)


# ------------------------------------------------------------------------------------------------ frames


def _shade_buffer(
    buf: RasterBuffer, K: np.ndarray, mats: list[Material], light: Light
) -> tuple[np.ndarray, np.ndarray]:
    """Shade all covered pixels of ``buf``: (flat pixel indices (M,), linear RGB (M,3))."""
    idx = buf.px_index
    v, u = np.divmod(idx, SIZE[0])
    z = buf.px_depth
    P = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=1).astype(np.float32)
    rgb = shade(P, buf.px_normal, buf.px_material, mats, light)
    return idx, rgb


def _sensor_noise(rng: np.random.Generator, sigma: float) -> np.ndarray:
    """(H,W,3) float32 image noise of std about ``sigma``: colour noise correlated over 2x2 pixels (as after
    demosaicing) plus per-pixel luminance noise (uniform, same variance)."""
    W, H = SIZE
    chroma = rng.standard_normal((H // 2, W // 2, 3), dtype=np.float32)
    chroma = cv2.resize(chroma, (W, H), interpolation=cv2.INTER_LINEAR)
    luma = (rng.random((H, W, 1), dtype=np.float32) - np.float32(0.5)) * np.float32(np.sqrt(12.0))
    return np.float32(sigma * 0.8) * chroma + np.float32(sigma * 0.6) * luma


@lru_cache(maxsize=4)
def _radius2(tool: str) -> np.ndarray:
    """(H,W) float32 squared distance to the principal point of ``tool``'s K in units of 0.6 W, capped at 1.5."""
    W, H = SIZE
    K = official_K(tool)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    r2 = ((xx - K[0, 2]) / (0.6 * W)) ** 2 + ((yy - K[1, 2]) / (0.6 * W)) ** 2
    return np.minimum(r2, 1.5).astype(np.float32)


def _dense_mask(px_index: np.ndarray) -> np.ndarray:
    """(H,W) uint8 mask, 255 at the flat pixel indices ``px_index`` (M,), else 0."""
    W, H = SIZE
    m = np.zeros(H * W, dtype=np.uint8)
    m[px_index] = 255
    return m.reshape(H, W)


def _blob_appearance(rng: np.random.Generator, kind: str, shape: tuple[int, int]) -> np.ndarray:
    """Linear RGB (h,w,3) texture of a tissue flap or a blood pool."""
    n1 = fractal_noise(rng, shape, base_cells=3, octaves=4)[..., None]
    if kind == "flap":
        base = np.array(rng.uniform([0.45, 0.16, 0.14], [0.75, 0.32, 0.28]), np.float32)
        tex = base * (1.0 + 0.18 * n1)
    else:  # blood
        base = np.array(rng.uniform([0.16, 0.005, 0.01], [0.3, 0.03, 0.03]), np.float32)
        spots = np.clip(fractal_noise(rng, shape, base_cells=20, octaves=2) - 2.0, 0, None)[..., None]
        tex = base * (1.0 + 0.1 * n1) + np.float32(rng.uniform(0.5, 2.0)) * spots
    return np.clip(tex, 0.0, None).astype(np.float32)


@dataclass
class ScenePose:
    """An accepted pose: R (3,3), t (3,) mm, R_shaft (3,3), the joint's and shaft's rasters, ``visible`` (M,) bool
    per joint pixel (not hidden by the shaft) and the number of rejected draws before it."""

    R: np.ndarray
    t: np.ndarray
    R_shaft: np.ndarray
    joint_buf: RasterBuffer
    shaft_buf: RasterBuffer
    visible: np.ndarray
    rejected: int


def accept_pose(
    rng: np.random.Generator, inst: InstrumentModel, K: np.ndarray, pose_prior: str, max_tries: int = 500
) -> ScenePose | None:
    """Draw poses of ``pose_prior`` until one shows the joint on at least `MIN_JOINT_PX` pixels, at most 3 % of
    them hidden by its own shaft; None after ``max_tries`` draws."""
    for attempt in range(max_tries):
        try:
            R, t, R_shaft = sample_pose(rng, K, inst, pose_prior)
        except PoseRejected:
            continue
        joint_buf = rasterize(inst.joint_mesh.transformed(R, t), K, SIZE, OBJ_JOINT)
        if joint_buf.count < MIN_JOINT_PX:
            continue
        shaft_buf = rasterize(inst.shaft_mesh.transformed(R_shaft, t), K, SIZE, OBJ_SHAFT)
        # visible (n_alone,) bool per joint pixel; ties go to the joint, as in `composite`
        visible = joint_buf.px_depth <= shaft_buf.depth_at(joint_buf.px_index)
        if np.count_nonzero(visible) >= MIN_UNOCCLUDED_VISIBLE * joint_buf.count:
            return ScenePose(R, t, R_shaft, joint_buf, shaft_buf, visible, attempt)
    return None


def render_frame(
    tool: str, split: str, index: int, seed: int, max_tries: int = 500, pose_prior: str = "surgripe"
) -> Frame:
    """Render frame ``index`` of ``tool``/``split`` (deterministic in (seed, tool, split, index, pose_prior)).

    Raises ValueError for an unknown tool or split, RuntimeError when no valid pose is found.
    """
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; expected one of {SPLITS}")
    inst = build_instrument(tool)
    K = official_K(tool)
    rng = frame_rng(seed, tool, split, index)
    occluded = split in OCCLUDED_SPLITS
    rejected = 0
    while rejected < max_tries:
        pose = accept_pose(rng, inst, K, pose_prior, max_tries - rejected)
        if pose is None:
            break
        rejected += pose.rejected + 1
        joint_buf, visible, n_alone = pose.joint_buf, pose.visible, pose.joint_buf.count
        buffers, blob, kind = [joint_buf, pose.shaft_buf], None, None
        if occluded:
            occ = _place_occluder(rng, K, joint_buf, visible, n_alone)
            if occ is None:
                continue
            kind, occ_buf, blob, visible = occ
            if occ_buf is not None:
                buffers.append(occ_buf)
        info = {
            "visible_fraction": float(np.count_nonzero(visible) / n_alone),
            "occluder": kind,
            "rejected": rejected - 1,
            "joint_px": int(n_alone),
        }
        return _finish(rng, tool, K, pose.R, pose.t, joint_buf, composite(buffers), visible, kind, blob, info)
    raise RuntimeError(f"no valid pose for {tool}/{split}/{index} after {max_tries} tries")


def _place_occluder(
    rng: np.random.Generator, K: np.ndarray, joint_buf: RasterBuffer, visible: np.ndarray, n_alone: int
) -> tuple[str, RasterBuffer | None, np.ndarray | None, np.ndarray] | None:
    """Try up to 12 occluders until the visible fraction is in `VISIBLE_RANGE_OCC`.

    ``visible`` (M,) bool: which joint pixels (``joint_buf.px_index``) are visible before the occluder.
    Returns (kind, raster of a 3D occluder or None, (H,W) bool mask of a 2D occluder or None, new visible
    (M,) bool), or None if none fits.
    """
    ys, xs = np.divmod(joint_buf.px_index, SIZE[0])
    joint_px = np.stack([xs, ys], axis=1).astype(np.float64)
    z_min = float(joint_buf.px_depth.min())
    lo, hi = VISIBLE_RANGE_OCC
    for _ in range(12):
        target = rng.uniform(1.0 - hi + 0.04, 1.0 - lo - 0.04)  # fraction to cover
        kind = str(rng.choice(["shaft", "flap", "blood"], p=[0.4, 0.35, 0.25]))
        if kind == "shaft":
            mesh = _shaft_occluder(rng, K, joint_px, z_min, target)
            if mesh is None:
                continue
            occ_buf, blob = rasterize(mesh, K, SIZE, OBJ_OCCLUDER), None
            vis = visible & (joint_buf.px_depth <= occ_buf.depth_at(joint_buf.px_index))
        else:
            poly, _ = _blob_occluder(rng, joint_px, target)
            occ_buf, blob = None, _fill(poly)
            vis = visible & ~blob.reshape(-1)[joint_buf.px_index]
        if lo <= np.count_nonzero(vis) / n_alone <= hi:
            return kind, occ_buf, blob, vis
    return None


def _finish(
    rng: np.random.Generator,
    tool: str,
    K: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    joint_buf: RasterBuffer,
    scene: RasterBuffer,
    visible: np.ndarray,
    kind: str | None,
    blob: np.ndarray | None,
    info: dict,
) -> Frame:
    """Shade the scene, add the tissue background and 2D occluder ``blob`` (H,W) bool, blur and noise.

    ``visible`` (M,) bool marks the visible joint pixels (``joint_buf.px_index``); ``info`` goes into the
    `Frame`.
    """
    W, H = SIZE
    z_joint = float(t[2])
    light = _light(rng, z_joint)
    mats = _materials(rng, tool)
    img = render_tissue(rng, K, SIZE, z_joint * rng.uniform(1.15, 2.0), light).reshape(-1, 3)
    idx, rgb = _shade_buffer(scene, K, mats, light)
    img[idx] = rgb
    img = img.reshape(H, W, 3)
    if blob is not None and kind is not None:
        ys, xs = np.nonzero(blob)
        y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
        tex = _blob_appearance(rng, kind, (int(y1 - y0), int(x1 - x0)))
        # soft darkening towards the rim gives the blob some relief
        m = blob[y0:y1, x0:x1]
        dist = cv2.distanceTransform(m.astype(np.uint8), cv2.DIST_L2, 3)
        rim = np.clip(dist / max(4.0, 0.15 * float(dist.max())), 0.0, 1.0)[..., None]
        shading = np.float32(light.intensity) * (0.55 + 0.45 * rim)
        img[y0:y1, x0:x1][m] = (tex * shading)[m]
    # vignetting of the endoscope optics
    img *= (1.0 - np.float32(rng.uniform(0.2, 0.5)) * _radius2(tool))[..., None]
    out = tone_map(img, exposure=float(rng.uniform(0.8, 1.3)))
    sigma = float(rng.uniform(0.35, 1.1))
    out = cv2.GaussianBlur(out, (0, 0), sigma)
    out += _sensor_noise(rng, float(rng.uniform(0.003, 0.02)))
    pose = np.concatenate([R, t[:, None]], axis=1).astype(np.float64)
    return Frame(
        image_bgr=to_uint8_bgr(out),
        mask=_dense_mask(joint_buf.px_index[visible]),
        pose=pose,
        depth=joint_buf.depth_or_zero(),
        info=info,
    )


# ----------------------------------------------------------------------------------------------- writing


def write_config(split_dir: Path, K: np.ndarray) -> None:
    """config.yaml of a split: K (3,3) row-major, no distortion, the model file joint.npy."""
    cfg = {
        "cam": {
            "camera_matrix": {"rows": 3, "cols": 3, "data": [float(v) for v in np.asarray(K).reshape(-1)]},
            "dist_coeff": None,
        },
        "dataset": {"3d_model": "joint.npy"},
    }
    (split_dir / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False, default_flow_style=None))


def write_frame(split_dir: Path, index: int, frame: Frame) -> None:
    """Write image/mask/pose/depth of ``frame`` as ``<index>`` under ``split_dir``."""
    if not cv2.imwrite(str(split_dir / "image" / f"{index}.png"), frame.image_bgr):
        raise OSError(f"cv2.imwrite failed for {split_dir / 'image' / f'{index}.png'}")
    if not cv2.imwrite(str(split_dir / "mask" / f"{index}.png"), frame.mask):
        raise OSError(f"cv2.imwrite failed for {split_dir / 'mask' / f'{index}.png'}")
    np.save(split_dir / "pose" / f"{index}.npy", frame.pose)
    np.save(split_dir / "depth" / f"{index}.npy", frame.depth)


_SUBDIRS = ("image", "mask", "pose", "depth")


def _prepare_split(split_dir: Path, n: int, inst: InstrumentModel, K: np.ndarray) -> None:
    """Create the folders, write config.yaml and joint.npy, and drop frames ``>= n`` left by an earlier run."""
    for sub in _SUBDIRS:
        d = split_dir / sub
        d.mkdir(parents=True, exist_ok=True)
        for f in d.iterdir():
            if f.stem.isdigit() and int(f.stem) >= n and f.suffix in (".png", ".npy"):
                f.unlink()
    write_config(split_dir, K)
    np.save(split_dir / "joint.npy", inst.joint_points.astype(np.float64))


def write_synth_info(out: Path, tools: Sequence[str], counts: Mapping[str, int], seed: int, prior: str) -> Path:
    """``<out>/synth.json``: how the data set was generated (seed, tools, counts, the pose prior's ranges)."""
    info = {"generator": "pico_dist.synth", "seed": int(seed), "tools": list(tools), "counts": dict(counts)}
    info["pose_prior"] = prior_ranges(prior)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "synth.json"
    path.write_text(json.dumps(info, indent=1))
    return path


def _job(args: tuple[str, str, str, int, int, str]) -> tuple[str, str, int, dict]:
    """Worker: render and write one frame (module-level, so spawn-safe)."""
    out, tool, split, index, seed, prior = args
    frame = render_frame(tool, split, index, seed, pose_prior=prior)
    write_frame(Path(out) / tool / split, index, frame)
    return tool, split, index, frame.info


def _init_worker() -> None:
    cv2.setNumThreads(1)


def generate_dataset(
    out: str | Path,
    tools: Sequence[str] = ("LND", "MBF"),
    counts: Mapping[str, int] = DEFAULT_COUNTS,
    seed: int = 0,
    workers: int = 1,
    progress: bool = True,
    pose_prior: str = "surgripe",
) -> Path:
    """Write a synthetic data set in the SurgRIPE layout under ``out``; returns ``Path(out)``.

    counts maps split name (TRAIN, TEST, TEST_OCC) to the number of frames; pose_prior is 'surgripe' or 'wide'
    (`pico_dist.synth.poses`). The files are byte-identical for the same seed whatever ``workers`` (frames
    render in a spawn Pool when ``workers > 1``). ``<out>/synth.json`` records the seed, counts and the prior's
    ranges (the reader ignores it).
    """
    out = Path(out)
    for tool in tools:
        if tool not in SUPPORTED_TOOLS:
            raise ValueError(f"unknown tool {tool!r}; supported: {list(SUPPORTED_TOOLS)}")
    for split, n in counts.items():
        if split not in SPLITS:
            raise ValueError(f"unknown split {split!r}; expected one of {SPLITS}")
        if int(n) < 0:
            raise ValueError(f"count of {split} must be >= 0, got {n}")
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if pose_prior not in POSE_PRIORS:
        raise ValueError(f"unknown pose prior {pose_prior!r}; choose one of {list(POSE_PRIORS)}")
    jobs: list[tuple[str, str, str, int, int, str]] = []
    for tool in tools:
        inst, K = build_instrument(tool), official_K(tool)
        for split in SPLITS:
            if split not in counts:
                continue
            n = int(counts[split])
            _prepare_split(out / tool / split, n, inst, K)
            jobs += [(str(out), tool, split, i, int(seed), pose_prior) for i in range(n)]
    write_synth_info(out, tools, counts, seed, pose_prior)
    bar = tqdm(total=len(jobs), disable=not progress, desc="synth", unit="frame")
    t0 = time.perf_counter()
    if workers == 1 or len(jobs) <= 1:
        for job in jobs:
            _job(job)
            bar.update()
    else:
        ctx = mp.get_context("spawn")
        with ctx.Pool(min(workers, len(jobs)), initializer=_init_worker) as pool:
            for _ in pool.imap_unordered(_job, jobs, chunksize=max(1, min(8, len(jobs) // (4 * workers)))):
                bar.update()
    bar.close()
    if progress and jobs:
        dt = time.perf_counter() - t0
        tqdm.write(f"synth: {len(jobs)} frames in {dt:.1f} s ({dt / len(jobs):.3f} s/frame, {workers} worker(s))")
    return out
