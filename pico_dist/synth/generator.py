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
one occluder in front of the joint (another instrument's shaft, a tissue flap or a blood pool) as an occlusion
profile says (`pico_dist.synth.occluders`: ``surgripe``, calibrated on the paper's occluded split, by default; or
``harsh``). Each split's ``occlusion.csv`` holds the hidden share of every frame (1 - mask pixels / pixels of the
joint rendered alone, the own shaft's share included) and the occluder's kind; the SurgRIPE reader ignores it.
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
from pico_dist.data.summary import OCCLUSION_FILE
from pico_dist.io import staged_folder
from pico_dist.synth.instrument import (
    MAT_CLEVIS,
    MAT_COLLAR,
    MAT_JAW,
    MAT_PIN,
    MAT_SHAFT,
    SUPPORTED_TOOLS,
    InstrumentModel,
    build_instrument,
)
from pico_dist.synth.occluders import (
    DEFAULT_OCCLUSION,
    MAT_OCCLUDER,
    Occlusion,
    blob_appearance,
    occlusion_profile,
    place_occluder,
    profile_record,
)
from pico_dist.synth.poses import POSE_PRIORS, SIZE, PoseRejected, prior_ranges, sample_pose
from pico_dist.synth.render import (
    Light,
    Material,
    RasterBuffer,
    composite,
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

OBJ_JOINT, OBJ_SHAFT = 0, 1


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
    r, g, b = (1.0, 1.0, 1.02) if tool == "LND" else (1.03, 1.0, 0.95)  # the tint
    clevis = Material(
        albedo=(j(0.14) * r, j(0.14) * g, j(0.14) * b),  # a jitter per channel
        specular=(steel * r, steel * g, steel * b),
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
    half = rng.standard_normal((H // 2, W // 2, 3), dtype=np.float32)
    chroma = cv2.resize(half, (W, H), interpolation=cv2.INTER_LINEAR)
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
    tool: str,
    split: str,
    index: int,
    seed: int,
    max_tries: int = 500,
    pose_prior: str = "surgripe",
    occlusion: str = DEFAULT_OCCLUSION,
) -> Frame:
    """Render frame ``index`` of ``tool``/``split`` (deterministic in (seed, tool, split, index, pose_prior), and
    for an occluded split the occlusion profile's name ``occlusion``; the other splits do not depend on it).

    Raises ValueError for an unknown tool, split or profile, RuntimeError when no valid pose is found.
    """
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; expected one of {SPLITS}")
    profile = occlusion_profile(occlusion)
    inst = build_instrument(tool)
    K = official_K(tool)
    rng = frame_rng(seed, tool, split, index)
    rejected = 0
    while rejected < max_tries:
        pose = accept_pose(rng, inst, K, pose_prior, max_tries - rejected)
        if pose is None:
            break
        rejected += pose.rejected + 1
        occ = None
        if split in OCCLUDED_SPLITS:
            occ = place_occluder(rng, K, pose.joint_buf, pose.visible, profile)
            if occ is None:  # no occluder fits this pose
                continue
        visible = pose.visible if occ is None else occ.visible
        n_alone = pose.joint_buf.count
        info = {
            "visible_fraction": float(np.count_nonzero(visible) / n_alone),
            "occluder": None if occ is None else occ.kind,
            "rejected": rejected - 1,
            "joint_px": int(n_alone),
        }
        occluder = [occ.raster] if occ is not None and occ.raster is not None else []
        buffers = [pose.joint_buf, pose.shaft_buf, *occluder]
        return _finish(rng, tool, K, pose, composite(buffers), visible, occ, info)
    raise RuntimeError(f"no valid pose for {tool}/{split}/{index} after {max_tries} tries")


def _paint_blob(rng: np.random.Generator, img: np.ndarray, tissue: np.ndarray, occ: Occlusion, light: Light) -> None:
    """Paint the 2D occluder ``occ.blob`` into img (H,W,3) linear RGB, in place: its own texture
    (`blob_appearance`), or for ``occ.scene_texture`` the scene's tissue (H,W,3) brightened as nearer; a soft
    darkening towards the rim gives it some relief."""
    assert occ.blob is not None  # `_finish` paints only an occlusion with a blob
    ys, xs = np.nonzero(occ.blob)
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    if occ.scene_texture:
        tex = tissue[y0:y1, x0:x1] * np.float32(rng.uniform(1.0, 1.5))
        gain = np.float32(1.0)
    else:
        tex = blob_appearance(rng, occ.kind, (int(y1 - y0), int(x1 - x0)))
        gain = np.float32(light.intensity)
    m = occ.blob[y0:y1, x0:x1]
    dist = cv2.distanceTransform(m.astype(np.uint8), cv2.DIST_L2, 3)
    rim = np.clip(dist / max(4.0, 0.15 * float(dist.max())), 0.0, 1.0)[..., None]
    img[y0:y1, x0:x1][m] = (tex * (gain * (0.55 + 0.45 * rim)))[m]


def _finish(
    rng: np.random.Generator,
    tool: str,
    K: np.ndarray,
    pose: ScenePose,
    scene: RasterBuffer,
    visible: np.ndarray,
    occ: Occlusion | None,
    info: dict,
) -> Frame:
    """Shade the scene, add the tissue background and a 2D occluder (``occ.blob``), blur and noise.

    ``visible`` (M,) bool marks the visible joint pixels (``pose.joint_buf.px_index``); ``info`` goes into the
    `Frame`.
    """
    W, H = SIZE
    z_joint = float(pose.t[2])
    light = _light(rng, z_joint)
    mats = _materials(rng, tool)
    tissue = render_tissue(rng, K, SIZE, z_joint * rng.uniform(1.15, 2.0), light)
    flat = tissue.reshape(-1, 3).copy() if occ is not None and occ.scene_texture else tissue.reshape(-1, 3)
    idx, rgb = _shade_buffer(scene, K, mats, light)
    flat[idx] = rgb
    img = flat.reshape(H, W, 3)
    if occ is not None and occ.blob is not None:
        _paint_blob(rng, img, tissue, occ, light)
    # vignetting of the endoscope optics
    img *= (1.0 - np.float32(rng.uniform(0.2, 0.5)) * _radius2(tool))[..., None]
    out = tone_map(img, exposure=float(rng.uniform(0.8, 1.3)))
    sigma = float(rng.uniform(0.35, 1.1))
    out = cv2.GaussianBlur(out, (0, 0), sigma)
    out += _sensor_noise(rng, float(rng.uniform(0.003, 0.02)))
    return Frame(
        image_bgr=to_uint8_bgr(out),
        mask=_dense_mask(pose.joint_buf.px_index[visible]),
        pose=np.concatenate([pose.R, pose.t[:, None]], axis=1).astype(np.float64),
        depth=pose.joint_buf.depth_or_zero(),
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


def _prepare_split(split_dir: Path, inst: InstrumentModel, K: np.ndarray) -> None:
    """Create the folders of a split in a new staging folder (`generate_dataset`), write config.yaml and joint.npy."""
    for sub in _SUBDIRS:
        (split_dir / sub).mkdir(parents=True, exist_ok=True)
    write_config(split_dir, K)
    np.save(split_dir / "joint.npy", inst.joint_points.astype(np.float64))


def write_synth_info(
    out: Path,
    tools: Sequence[str],
    counts: Mapping[str, int],
    seed: int,
    prior: str,
    occlusion: str = DEFAULT_OCCLUSION,
) -> Path:
    """``<out>/synth.json``: how the data set was generated (seed, tools, counts, the pose prior's ranges, the
    occlusion profile of TEST_OCC)."""
    info = {"generator": "pico_dist.synth", "seed": int(seed), "tools": list(tools), "counts": dict(counts)}
    info["pose_prior"] = prior_ranges(prior)
    info["occlusion"] = profile_record(occlusion_profile(occlusion))
    out.mkdir(parents=True, exist_ok=True)
    path = out / "synth.json"
    path.write_text(json.dumps(info, indent=1))
    return path


def write_occlusion_table(split_dir: Path, infos: Sequence[dict]) -> Path:
    """``<split_dir>/occlusion.csv``: per frame (in index order) its hidden share (6 decimals) and occluder kind
    (``none`` without one), from the frames' ``info`` (`render_frame`)."""
    lines = ["frame,hidden_share,occluder"]
    for i, info in enumerate(infos):
        lines.append(f"{i},{1.0 - info['visible_fraction']:.6f},{info['occluder'] or 'none'}")
    path = split_dir / OCCLUSION_FILE
    path.write_text("\n".join(lines) + "\n")
    return path


Job = tuple[str, str, str, int, int, str, str]  # out, tool, split, index, seed, pose prior, occlusion profile


def _job(args: Job) -> tuple[str, str, int, dict]:
    """Worker: render and write one frame (module-level, so spawn-safe)."""
    out, tool, split, index, seed, prior, occlusion = args
    frame = render_frame(tool, split, index, seed, pose_prior=prior, occlusion=occlusion)
    write_frame(Path(out) / tool / split, index, frame)
    return tool, split, index, frame.info


def _init_worker() -> None:
    cv2.setNumThreads(1)


def _run_jobs(jobs: list[Job], workers: int, progress: bool) -> list[tuple[str, str, int, dict]]:
    """Render and write every job (in a spawn Pool when ``workers > 1``); the jobs' (tool, split, index, info)."""
    bar = tqdm(total=len(jobs), disable=not progress, desc="synth", unit="frame")
    t0 = time.perf_counter()
    done = []
    if workers == 1 or len(jobs) <= 1:
        for job in jobs:
            done.append(_job(job))
            bar.update()
    else:
        ctx = mp.get_context("spawn")
        with ctx.Pool(min(workers, len(jobs)), initializer=_init_worker) as pool:
            for result in pool.imap_unordered(_job, jobs, chunksize=max(1, min(8, len(jobs) // (4 * workers)))):
                done.append(result)
                bar.update()
    bar.close()
    if progress and jobs:
        dt = time.perf_counter() - t0
        tqdm.write(f"synth: {len(jobs)} frames in {dt:.1f} s ({dt / len(jobs):.3f} s/frame, {workers} worker(s))")
    return done


def _check_arguments(
    tools: Sequence[str], counts: Mapping[str, int], seed: int, workers: int, pose_prior: str, occlusion: str
) -> None:
    """ValueError naming the first bad argument of `generate_dataset`."""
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
    occlusion_profile(occlusion)


def generate_dataset(
    out: str | Path,
    tools: Sequence[str] = ("LND", "MBF"),
    counts: Mapping[str, int] = DEFAULT_COUNTS,
    seed: int = 0,
    workers: int = 1,
    progress: bool = True,
    pose_prior: str = "surgripe",
    occlusion: str = DEFAULT_OCCLUSION,
    overwrite: bool = False,
) -> Path:
    """Write a synthetic data set in the SurgRIPE layout under ``out``; returns ``Path(out)``.

    ``out`` must be new or empty, unless ``overwrite``: a data set is never written into (or over) a folder that
    holds something else. The set is written into a staging folder beside ``out`` and renamed into place when
    complete (`pico_dist.io.staged_folder`), so an interrupted run leaves ``out`` as it was.

    counts maps split name (TRAIN, TEST, TEST_OCC) to the number of frames; pose_prior is 'surgripe' or 'wide'
    (`pico_dist.synth.poses`); occlusion the profile of TEST_OCC's occluders (`pico_dist.synth.occluders`:
    'surgripe' or 'harsh'; TRAIN and TEST are the same whatever it is). The files are byte-identical for the same
    seed whatever ``workers`` (frames render in a spawn Pool when ``workers > 1``). ``<out>/synth.json`` records
    the seed, counts, the prior's ranges and the occlusion profile, each split's ``occlusion.csv`` the hidden share
    of its frames (the reader ignores both).
    """
    out = Path(out)
    _check_arguments(tools, counts, seed, workers, pose_prior, occlusion)
    with staged_folder(out, "pico-dist synth", overwrite) as staging:
        jobs: list[Job] = []
        for tool in tools:
            inst, K = build_instrument(tool), official_K(tool)
            for split in SPLITS:
                if split not in counts:
                    continue
                n = int(counts[split])
                _prepare_split(staging / tool / split, inst, K)
                jobs += [(str(staging), tool, split, i, int(seed), pose_prior, occlusion) for i in range(n)]
        write_synth_info(staging, tools, counts, seed, pose_prior, occlusion)
        infos: dict[tuple[str, str], dict[int, dict]] = {}
        for tool, split, index, info in _run_jobs(jobs, workers, progress):
            infos.setdefault((tool, split), {})[index] = info
        for (tool, split), by_index in infos.items():
            write_occlusion_table(staging / tool / split, [by_index[i] for i in range(len(by_index))])
    return out
