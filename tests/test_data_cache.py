"""The frame cache and the batched photometric augmentation: the same items bit for bit with the cache on or off
(and as a crop of the whole frame), a shared, keyed, memory-mapped cache, roll on the crop with the geometry of a
roll of the frame, and photometric augmentation on batches with the reference's operations and distribution."""

from __future__ import annotations

import json
import math
import mmap
import os

import numpy as np
import pytest
import torch
import yaml
from helpers import run, smoke_command
from scipy.stats import ks_2samp
from torchvision.transforms.v2 import functional as TF

from pico_dist.data.augment import photometric, roll_about_optical_axis, roll_homography
from pico_dist.data.config import AugmentConfig, FrameCacheConfig
from pico_dist.data.crop import crop_depth, crop_mask, crop_rgb, mask_box
from pico_dist.data.dataset import (
    DataConfig,
    PICODataset,
    clip_to_frame,
    normalise_image,
    rolled_mask_box,
    warp_crops,
)
from pico_dist.data.frame_cache import region_from_frame
from pico_dist.data.photometric import (
    adjust_brightness,
    adjust_contrast,
    adjust_hue,
    adjust_saturation,
    gaussian_blur,
    photometric_batch,
    photometric_generator,
    prepare_images,
)
from pico_dist.data.pseudo_depth import PseudoDepthCache
from pico_dist.data.surgripe import SurgRIPESplit
from pico_dist.geometry.camera import crop_affine
from pico_dist.losses import LossConfig

AUG = AugmentConfig(box_shift=0.1, box_scale=0.15, roll_deg=30)


def items(ds: PICODataset, seed: int = 0) -> list[dict]:
    torch.manual_seed(seed)
    return [ds[i] for i in range(len(ds))]


def assert_same_items(a: list[dict], b: list[dict]) -> None:
    for x, y in zip(a, b, strict=True):
        assert x.keys() == y.keys()
        for k, v in x.items():
            if isinstance(v, torch.Tensor):
                assert torch.equal(v, y[k]), (x["name"], k)
            else:
                assert v == y[k], (x["name"], k)


def dataset(root, cache, enabled: bool, train: bool = False, **data) -> PICODataset:
    cfg = DataConfig(frame_cache=FrameCacheConfig(enabled=enabled), **data)
    return PICODataset(SurgRIPESplit(root, "LND", "TRAIN"), config=cfg, cache_dir=cache, train=train)


@pytest.mark.parametrize(
    "data",
    [{}, {"square": True, "image_size": 128}, {"augment": AUG}, {"augment": AUG, "square": True}],
    ids=["paper", "square-128", "jitter+roll", "jitter+roll+square"],
)
def test_cached_items_equal_uncached_bit_for_bit(synth_root, tmp_path, data) -> None:
    train = "augment" in data
    plain = items(dataset(synth_root, tmp_path / "off", False, train, **data))
    cached = dataset(synth_root, tmp_path / "on", True, train, **data)
    building = items(cached)  # the first pass decodes and writes the cache
    assert cached.frame_cache.misses == len(cached) and cached.frame_cache.hits == 0
    reading = items(cached)  # the second reads it back
    assert cached.frame_cache.hits == len(cached) and cached.fallbacks == 0
    assert_same_items(plain, building)
    assert_same_items(plain, reading)


def test_unaugmented_items_are_the_crops_of_the_whole_frame(synth_root, tmp_path) -> None:
    """What the Dataset gave before the cache: the crop functions on the decoded frame, bit for bit."""
    ds = dataset(synth_root, tmp_path, True)
    items(ds)  # build
    depth_cache = PseudoDepthCache(tmp_path, ds.config.pseudo_depth)
    out = (224, 224)
    for i in range(len(ds)):
        b, s = ds[i], ds.split[i]
        box = mask_box(s.mask, 30.0)
        depth = depth_cache.get(ds.split.model_points, s.pose, s.K, s.mask.shape[::-1])
        assert torch.equal(b["image"], normalise_image(crop_rgb(s.rgb, box, out)))
        assert torch.equal(b["mask"][0], torch.from_numpy(crop_mask(s.mask, box, out).astype(np.float32)))
        assert torch.equal(b["depth"][0], torch.from_numpy(crop_depth(depth, box, out)))
        assert torch.equal(b["box"], torch.from_numpy(box).float())


def test_cache_is_shared_keyed_and_memory_mapped(synth_root, tmp_path) -> None:
    first = dataset(synth_root, tmp_path, True)
    items(first)
    entries = sorted(p for p in (tmp_path / "frames").glob("*/*") if p.is_dir())
    assert len(entries) == len(first)
    other_trial = dataset(synth_root, tmp_path, True, image_size=96)  # another crop size reads the same regions
    items(other_trial)
    assert other_trial.frame_cache.hits == len(other_trial) and other_trial.frame_cache.misses == 0
    i = 3
    f = first.split.frames[i]
    key_region = other_trial._region(i)
    assert isinstance(key_region.rgb.base.base.obj, mmap.mmap) and not key_region.rgb.flags.writeable  # mapped
    os.utime(f.image, ns=(f.image.stat().st_atime_ns, f.image.stat().st_mtime_ns + 10**9))  # a changed image
    changed = dataset(synth_root, tmp_path, True)
    changed[i]
    assert changed.frame_cache.misses == 1
    margin = dataset(synth_root, tmp_path, True, margin_px=10.0)  # another margin: other regions
    margin[0]
    assert margin.frame_cache.misses == 1
    # A region holds less than the frame: the rgb patch is the context box, mask and depth their own boxes.
    s = first.split[0]
    region = first._region(0)
    assert region.rgb.size < s.rgb.size and region.mask.shape[0] * region.mask.shape[1] < s.mask.size


def test_a_crop_beyond_the_cached_region_reads_the_files_with_the_same_result(synth_root, tmp_path) -> None:
    wide = AugmentConfig(box_shift=0.5, box_scale=0.9)
    split = SurgRIPESplit(synth_root, "LND", "TRAIN")

    def make(enabled: bool, cache) -> PICODataset:
        cfg = DataConfig(augment=wide, frame_cache=FrameCacheConfig(enabled=enabled, context=0.0))
        return PICODataset(split, config=cfg, cache_dir=cache, train=True)

    cached = make(True, tmp_path / "on")
    with pytest.warns(UserWarning, match="needs more of the frame than the cached region"):
        got = items(cached)
    assert cached.fallbacks > 0
    with pytest.warns(UserWarning):
        assert_same_items(items(make(False, tmp_path / "off")), got)


@pytest.mark.parametrize("deg", [-30.0, -12.5, 7.0, 30.0])
def test_roll_of_the_crop_is_the_roll_of_the_frame(synth_root, tmp_path, deg) -> None:
    """The crop warped once (roll composed with the crop) against the frame rolled, then cropped: the same pose,
    box within a pixel, the same mask up to nearest-pixel rounding, the same picture up to one bilinear pass."""
    split = SurgRIPESplit(synth_root, "LND", "TRAIN")
    depth_cache = PseudoDepthCache(tmp_path, DataConfig().pseudo_depth)
    out = (224, 224)
    for i in (0, 5, 11):
        s = split[i]
        depth = depth_cache.get(split.model_points, s.pose, s.K, s.mask.shape[::-1])
        angle = math.radians(deg)
        rgb_r, mask_r, depth_r, pose_r = roll_about_optical_axis(s.rgb, s.mask, depth, s.pose, s.K, angle)
        box_old = mask_box(mask_r, 30.0)
        old = crop_rgb(rgb_r, box_old, out), crop_mask(mask_r, box_old, out), crop_depth(depth_r, box_old, out)
        region = region_from_frame(s.rgb, s.mask, depth, s.pose, 30.0, 1.0)
        Rz, H = roll_homography(s.K, angle)
        tight = rolled_mask_box(region, H)
        box_new = tight + np.array([-30.0, -30.0, 30.0, 30.0])
        np.testing.assert_allclose(Rz @ s.pose, pose_r)
        assert np.abs(box_new - box_old).max() <= 1.0
        new = clip_to_frame(*warp_crops(s.rgb, s.mask, depth, crop_affine(box_old, out) @ H, out), box_old, (960, 540))
        diff = np.abs(new[0].astype(np.float32) - old[0].astype(np.float32))
        assert diff.mean() < 3.0, diff.mean()  # of 255; one bilinear pass instead of two
        inter, union = (new[1] & old[1]).sum(), (new[1] | old[1]).sum()
        assert inter / union > 0.97
        both = (new[2] > 0) & (old[2] > 0)
        assert both.sum() > 0.95 * (old[2] > 0).sum()
        d = np.abs(new[2][both] - old[2][both])
        assert np.median(d) == 0 and d.mean() < 0.5  # mm: nearest-pixel choices at the splat's steep edges


def test_default_context_covers_jitter_and_roll(synth_root, tmp_path) -> None:
    for square in (False, True):
        ds = dataset(synth_root, tmp_path, True, True, augment=AUG, square=square)
        for seed in range(3):
            items(ds, seed)
        assert ds.fallbacks == 0


# ---------------------------------------------------------------------------------------------- photometric


def test_batched_colour_ops_are_torchvisions_per_sample() -> None:
    g = torch.Generator().manual_seed(0)
    x = torch.rand(5, 3, 24, 24, generator=g)
    f = torch.rand(5, generator=g) * 1.2 + 0.4
    hue = torch.rand(5, generator=g) - 0.5
    for ours, theirs, factor in (
        (adjust_brightness, TF.adjust_brightness, f),
        (adjust_contrast, TF.adjust_contrast, f),
        (adjust_saturation, TF.adjust_saturation, f),
        (adjust_hue, TF.adjust_hue, hue),
    ):
        got = ours(x, factor)
        for i in range(5):
            torch.testing.assert_close(got[i], theirs(x[i], float(factor[i])), atol=1e-6, rtol=0)


def test_batched_blur_is_a_gaussian_blur_per_sample() -> None:
    x = torch.rand(3, 3, 32, 32, generator=torch.Generator().manual_seed(1))
    sigma = torch.tensor([0.5, 1.0, 1.5])
    got = gaussian_blur(x, sigma)
    for i in range(3):
        torch.testing.assert_close(got[i], TF.gaussian_blur(x[i], [11, 11], [float(sigma[i])] * 2), atol=1e-5, rtol=0)


def _statistics(images01: np.ndarray) -> dict[str, np.ndarray]:
    """Per image (N,H,W,3) in [0,1]: mean, contrast (std), colourfulness (mean channel spread), red share."""
    return {
        "mean": images01.mean(axis=(1, 2, 3)),
        "std": images01.std(axis=(1, 2, 3)),
        "spread": (images01.max(axis=3) - images01.min(axis=3)).mean(axis=(1, 2)),
        "red": images01[..., 0].mean(axis=(1, 2)) / images01.mean(axis=(1, 2, 3)).clip(1e-6),
    }


@pytest.mark.slow
def test_batched_photometric_has_the_references_distribution(synth_root, tmp_path) -> None:
    """The same crop augmented N times by the per-crop reference and by the batched version: per-image statistics
    (brightness, contrast, colourfulness, hue) come from the same distributions (two-sample KS tests)."""
    ds = dataset(synth_root, tmp_path, True, image_size=64)
    crop = (ds[2]["image"].permute(1, 2, 0).numpy() * np.array([0.229, 0.224, 0.225]) + [0.485, 0.456, 0.406]) * 255
    crop = crop.round().clip(0, 255).astype(np.uint8)
    cfg = AugmentConfig(photometric=True)
    n = 250
    ref = np.stack([photometric(crop, cfg, np.random.default_rng(k)) for k in range(n)]).astype(np.float32) / 255
    batch = normalise_image(crop)[None].repeat(n, 1, 1, 1)
    out = photometric_batch(batch, cfg, photometric_generator(0, 0, 0, "cpu"))
    ours = (out.permute(0, 2, 3, 1).numpy() * [0.229, 0.224, 0.225] + [0.485, 0.456, 0.406]).clip(0, 1)
    a, b = _statistics(ref), _statistics(ours.astype(np.float32))
    for k in a:
        assert ks_2samp(a[k], b[k]).pvalue > 0.01, (k, a[k].mean(), b[k].mean())


def test_photometric_draws_follow_seed_epoch_and_rank() -> None:
    x = torch.zeros(4, 3, 16, 16)
    cfg = AugmentConfig(photometric=True)
    run = [
        photometric_batch(x, cfg, photometric_generator(0, e, r, "cpu")) for e, r in ((0, 0), (0, 0), (1, 0), (0, 1))
    ]
    assert torch.equal(run[0], run[1]) and not torch.equal(run[0], run[2]) and not torch.equal(run[0], run[3])
    assert not torch.equal(run[0][0], run[0][1])  # samples of one batch get their own draws


@pytest.mark.slow
def test_training_runs_with_every_augmentation_on(synth_root, tmp_path) -> None:
    """The loop applies the batched photometric part on the device; roll, jitter and occluders come from the cached
    regions."""
    overrides = [
        "data.augment.photometric=true",
        "data.augment.roll_deg=30",
        "data.augment.box_shift=0.1",
        "data.augment.box_scale=0.15",
        "data.augment.occlusion_probability=0.5",
        "train.epochs=1",
        "data.max_frames=8",
        "eval.at_end=false",
    ]
    run(smoke_command(synth_root, tmp_path / "run", *overrides), tmp_path)
    frames = list((tmp_path / "cache" / "frames").glob("*/*/meta.json"))
    assert len(frames) == 8  # the 6 train and 2 val frames, decoded once
    saved = yaml.safe_load((tmp_path / "run" / "config.yaml").read_text())["data"]["augment"]
    assert saved["photometric"] and saved["roll_deg"] == 30 and saved["occlusion_probability"] == 0.5
    (epoch,) = json.loads((tmp_path / "run" / "history.json").read_text())
    terms = ["loss", *LossConfig(preset="full").active]  # the total and each of full's seven terms
    losses = {k: epoch[f"train/{k}"] for k in terms}
    assert all(math.isfinite(v) and v >= 0 for v in losses.values()), losses


def test_training_items_carry_uint8_images_that_the_device_normalises_bit_for_bit(synth_root, tmp_path) -> None:
    split = SurgRIPESplit(synth_root, "LND", "TRAIN")
    as_float = PICODataset(split, [0, 1, 2], cache_dir=tmp_path)
    as_uint8 = PICODataset(split, [0, 1, 2], cache_dir=tmp_path, normalise=False)
    u8 = torch.stack([as_uint8[i]["image"] for i in range(3)])
    assert u8.dtype == torch.uint8 and u8.shape == (3, 3, 224, 224)
    assert torch.equal(prepare_images(u8), torch.stack([as_float[i]["image"] for i in range(3)]))
    augmented = prepare_images(u8, AugmentConfig(photometric=True), photometric_generator(0, 0, 0, "cpu"))
    assert augmented.dtype == torch.float32 and not torch.equal(augmented, prepare_images(u8))


def test_a_damaged_entry_is_rebuilt(synth_root, tmp_path) -> None:
    ds = dataset(synth_root, tmp_path, True)
    first = ds[0]
    (entry,) = [p for p in (tmp_path / "frames").glob("*/*") if p.is_dir()]
    (entry / "meta.json").write_text("{not json")
    again = dataset(synth_root, tmp_path, True)
    assert_same_items([first], [again[0]])
    assert again.frame_cache.misses == 1 and json.loads((entry / "meta.json").read_text())["version"] == 1
