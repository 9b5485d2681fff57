"""Tests of the synthetic SurgRIPE generator (pico_dist.synth.generator) and the procedural instruments."""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from helpers import iou, one_worker, splat_mask

from pico_dist.constants import IMAGE_HEIGHT_PX, IMAGE_WIDTH_PX, OFFICIAL_DIAMETER_MM, official_K
from pico_dist.synth.generator import SIZE, PoseRejected, frame_rng, generate_dataset, sample_pose
from pico_dist.synth.instrument import build_instrument
from pico_dist.synth.occluders import DEFAULT_OCCLUSION, OCCLUSION_PROFILES
from pico_dist.synth.render import rasterize

pytestmark = one_worker(__name__)  # its module-scoped fixture is built once

TOOLS = ("LND", "MBF")
COUNTS = {"TRAIN": 6, "TEST": 2, "TEST_OCC": 4}
SUBDIRS = {"image": ".png", "mask": ".png", "pose": ".npy", "depth": ".npy"}


def _hashes(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def _frames(root: Path, tool: str, split: str):
    """Yield (mask bool (H,W), pose (3,4), depth (H,W), joint (N,3), K (3,3)) of every frame of a split."""
    d = root / tool / split
    joint = np.load(d / "joint.npy")
    cfg = yaml.safe_load((d / "config.yaml").read_text())
    K = np.array(cfg["cam"]["camera_matrix"]["data"], dtype=np.float64).reshape(3, 3)
    for i in range(COUNTS[split]):
        mask = cv2.imread(str(d / "mask" / f"{i}.png"), cv2.IMREAD_UNCHANGED) > 0
        yield mask, np.load(d / "pose" / f"{i}.npy"), np.load(d / "depth" / f"{i}.npy"), joint, K


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("synth") / "seed0"
    assert generate_dataset(out, TOOLS, COUNTS, seed=0, workers=1, progress=False) == out
    return out


def test_layout_and_file_formats(dataset: Path) -> None:
    for tool in TOOLS:
        K = official_K(tool)
        for split, n in COUNTS.items():
            d = dataset / tool / split
            for sub, ext in SUBDIRS.items():
                names = sorted(p.name for p in (d / sub).iterdir())
                assert names == sorted(f"{i}{ext}" for i in range(n)), (d / sub, names)
            cfg = yaml.safe_load((d / "config.yaml").read_text())
            assert cfg == {
                "cam": {"camera_matrix": {"rows": 3, "cols": 3, "data": K.reshape(-1).tolist()}, "dist_coeff": None},
                "dataset": {"3d_model": "joint.npy"},
            }
            joint = np.load(d / "joint.npy")
            assert joint.shape == (30000, 3) and joint.dtype == np.float64
            for i in range(n):
                img = cv2.imread(str(d / "image" / f"{i}.png"), cv2.IMREAD_UNCHANGED)
                assert img.shape == (540, 960, 3) and img.dtype == np.uint8
                assert img.std() > 5  # not a flat image
                mask = cv2.imread(str(d / "mask" / f"{i}.png"), cv2.IMREAD_UNCHANGED)
                assert mask.shape == (540, 960) and mask.dtype == np.uint8
                assert set(np.unique(mask)) <= {0, 255} and (mask > 0).sum() > 100
                pose = np.load(d / "pose" / f"{i}.npy")
                assert pose.shape == (3, 4) and pose.dtype == np.float64
                depth = np.load(d / "depth" / f"{i}.npy")
                assert depth.shape == (540, 960) and depth.dtype == np.float32


def test_poses_are_rotations_at_laparoscopic_depth(dataset: Path) -> None:
    for tool in TOOLS:
        for split in COUNTS:
            for _, pose, _, _, _ in _frames(dataset, tool, split):
                R, t = pose[:, :3], pose[:, 3]
                np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
                assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-9)
                assert 50.0 <= t[2] <= 200.0


def test_joint_diameter_is_official(dataset: Path) -> None:
    for tool in TOOLS:
        joint = np.load(dataset / tool / "TRAIN" / "joint.npy")
        diam = np.linalg.norm(joint.max(0) - joint.min(0))
        assert abs(diam / OFFICIAL_DIAMETER_MM[tool] - 1.0) < 0.005
        # the origin (wrist pivot) lies inside the joint's bounding box
        assert (joint.min(0) < 0).all() and (joint.max(0) > 0).all()


def test_masks_agree_with_projected_model(dataset: Path) -> None:
    ious = []
    for tool in TOOLS:
        for split in ("TRAIN", "TEST"):
            for mask, pose, _, joint, K in _frames(dataset, tool, split):
                ious.append(iou(mask, splat_mask(joint, pose, K, (IMAGE_WIDTH_PX, IMAGE_HEIGHT_PX))))
    print(f"\nmask vs projected joint.npy IoU: min {min(ious):.3f}, mean {np.mean(ious):.3f}")
    assert min(ious) > 0.85


def test_depth_agrees_with_mask_and_pose(dataset: Path) -> None:
    ious = []
    for tool in TOOLS:
        for split in COUNTS:
            for mask, pose, depth, joint, _ in _frames(dataset, tool, split):
                alone = depth > 0
                assert not (mask & ~alone).any()  # visible joint pixels are joint pixels
                z = (joint @ pose[:, :3].T + pose[:, 3])[:, 2]
                tol = 0.02 * OFFICIAL_DIAMETER_MM[tool]
                assert depth[alone].min() >= z.min() - tol and depth[alone].max() <= z.max() + tol
                if split == "TEST_OCC":
                    lo, hi = OCCLUSION_PROFILES[DEFAULT_OCCLUSION].visible_range
                    assert lo <= mask.sum() / alone.sum() <= hi
                else:
                    ious.append(iou(mask, alone))
    print(f"\nmask vs depth>0 IoU on unoccluded frames: min {min(ious):.3f}")
    assert min(ious) > 0.95


def test_same_seed_byte_identical_across_workers_other_seed_differs(dataset: Path, tmp_path: Path) -> None:
    again = generate_dataset(tmp_path / "seed0_w2", TOOLS, COUNTS, seed=0, workers=2, progress=False)
    ref, new = _hashes(dataset), _hashes(again)
    assert len(ref) == 2 * (3 * sum(COUNTS.values()) + sum(COUNTS.values()) + 3 * len(COUNTS)) + 1  # + synth.json
    assert ref == new
    other = generate_dataset(tmp_path / "seed1", ("LND",), {"TRAIN": 2}, seed=1, workers=1, progress=False)
    h1 = _hashes(other)
    for i in range(2):
        for sub in ("image/{}.png", "pose/{}.npy"):
            key = f"LND/TRAIN/{sub.format(i)}"
            assert h1[key] != ref[key]
    assert h1["LND/TRAIN/joint.npy"] == ref["LND/TRAIN/joint.npy"]  # the instrument does not depend on the seed


def test_shaft_enters_from_the_image_border() -> None:
    inst = build_instrument("MBF")
    K = official_K("MBF")
    rng = frame_rng(0, "MBF", "TEST", 123)
    done = 0
    while done < 5:
        try:
            R, t, R_shaft = sample_pose(rng, K, inst)
        except PoseRejected:
            continue
        shaft = rasterize(inst.shaft_mesh.transformed(R_shaft, t), K, SIZE).mask
        border = np.concatenate([shaft[0], shaft[-1], shaft[:, 0], shaft[:, -1]])
        assert border.any()
        # the joint's rotation is the shaft frame times an articulation of at most ~70° pitch and yaw
        R_art = R_shaft.T @ R
        assert np.degrees(np.arccos(np.clip(R_art[2, 2], -1, 1))) <= 100.0
        done += 1


def test_bad_arguments_raise() -> None:
    with pytest.raises(ValueError, match="tool"):
        build_instrument("XYZ")
    with pytest.raises(ValueError, match="tool"):
        generate_dataset("/nonexistent", tools=("XYZ",), progress=False)
    with pytest.raises(ValueError, match="split"):
        generate_dataset("/nonexistent", tools=("LND",), counts={"VAL": 1}, progress=False)
