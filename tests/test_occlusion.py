"""Synthetic occluders (`pico_dist.data.augment.occlude`): the pose stays, the mask and depth targets lose exactly
the hidden pixels, nothing outside the occluder changes, and the hidden share follows the drawn one."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from pico_dist.data.augment import occlude, occluder_mask
from pico_dist.data.config import AugmentConfig
from pico_dist.data.dataset import PICODataset
from pico_dist.data.surgripe import SurgRIPESplit
from pico_dist.train.config import load_config

S = 96


def blob_joint(cx: float, cy: float, rx: float, ry: float) -> np.ndarray:
    yy, xx = np.mgrid[0:S, 0:S]
    return ((xx - cx) / rx) ** 2 + ((yy - cy) / ry) ** 2 <= 1.0


joints = st.builds(
    blob_joint,
    st.floats(25, 70),
    st.floats(25, 70),
    st.floats(8, 25),
    st.floats(8, 25),
)


@settings(max_examples=60, deadline=None)
@given(joint=joints, seed=st.integers(0, 2**31 - 1))
def test_an_occluder_hides_part_of_the_joint_and_leaves_the_rest_untouched(joint, seed) -> None:
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, (S, S, 3), dtype=np.uint8)
    depth = np.where(joint, 80.0, 0.0).astype(np.float32)
    cfg = AugmentConfig(occlusion_probability=1.0)
    rgb2, mask2, depth2 = occlude(rgb, joint, depth, np.random.default_rng(seed), cfg)
    hidden = joint & ~mask2
    assert not (mask2 & ~joint).any()  # the mask only loses pixels
    assert mask2.any()  # never the whole joint
    assert np.all(depth2[hidden] == 0.0) and np.array_equal(depth2[mask2], depth[mask2])
    changed = (rgb2 != rgb).any(axis=2)
    assert np.array_equal(rgb2[~changed], rgb[~changed]) and changed[hidden].mean() > 0.9  # painted where hidden
    assert rgb.dtype == rgb2.dtype == np.uint8 and depth2.dtype == np.float32


@pytest.mark.parametrize("cover", [0.2, 0.4, 0.6])
def test_shafts_and_blobs_hide_the_drawn_share_of_the_joint(cover) -> None:
    joint = blob_joint(48, 48, 20, 12)
    shares: dict[bool, list[float]] = {True: [], False: []}
    for seed in range(40):
        occ, shaft = occluder_mask(joint, np.random.default_rng(seed), cover)
        shares[shaft].append(occ[joint].mean())
    for kind in (True, False):
        assert len(shares[kind]) > 10 and abs(np.median(shares[kind]) - cover) < 0.03, kind


def test_no_draw_no_joint_or_probability_zero_is_the_identity() -> None:
    rgb = np.full((S, S, 3), 7, np.uint8)
    joint, depth = blob_joint(48, 48, 10, 10), np.zeros((S, S), np.float32)
    for cfg, mask in ((AugmentConfig(), joint), (AugmentConfig(occlusion_probability=1.0), np.zeros_like(joint))):
        out = occlude(rgb, mask, depth, np.random.default_rng(0), cfg)
        assert out[0] is rgb and out[1] is mask and out[2] is depth


@pytest.mark.parametrize(
    "override, message",
    [
        ("data.augment.occlusion_probability=1.5", "occlusion_probability"),
        ("data.augment.occlusion_min=0.7", "occlusion_min/max"),
    ],
)
def test_bad_occlusion_settings_are_named(override, message) -> None:
    with pytest.raises(ValueError, match=message):
        load_config(None, [override])


def test_occluded_training_items_keep_the_pose_and_lose_mask_pixels(synth_root, tmp_path) -> None:
    split = SurgRIPESplit(synth_root, "LND", "TRAIN")
    plain = PICODataset(split, [0, 1, 2, 3], cache_dir=tmp_path, train=True)
    occluded = PICODataset(
        split,
        [0, 1, 2, 3],
        load_config(None, ["data.augment.occlusion_probability=1.0"]).data,
        cache_dir=tmp_path,
        train=True,
    )
    for i in range(4):
        a, b = plain[i], occluded[i]
        for key in ("R", "xy", "z", "pose", "box", "K"):
            assert torch.equal(a[key], b[key]), key
        m_a, m_b = a["mask"] > 0, b["mask"] > 0
        assert not (m_b & ~m_a).any() and 0 < m_b.sum() < m_a.sum()
        assert torch.all(b["depth"][m_a & ~m_b] == 0)
