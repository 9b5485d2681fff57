"""Crops, targets and the torch Dataset: exact round trips, padding, augmentation consistency, workers."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from helpers import projected_pixels
from torch.utils.data import DataLoader

from pico_dist.data.augment import roll_about_optical_axis
from pico_dist.data.config import AugmentConfig, DataConfig
from pico_dist.data.crop import EmptyMaskError, crop_mask, crop_rgb, mask_box, square_box
from pico_dist.data.dataset import PICODataset, train_val_split
from pico_dist.data.surgripe import SurgRIPESplit
from pico_dist.geometry import compose_pose, decode_pose, geodesic_angle, project, transform_points


def test_mask_box_margin_and_square() -> None:
    m = np.zeros((540, 960), bool)
    m[100:151, 200:301] = True  # rows 100..150, cols 200..300
    np.testing.assert_array_equal(mask_box(m, 30), [170, 70, 331, 181])
    sq = mask_box(m, 30, square=True)
    assert sq[2] - sq[0] == pytest.approx(sq[3] - sq[1])
    np.testing.assert_allclose(square_box(np.array([0.0, 0, 10, 4])), [0, -3, 10, 7])
    with pytest.raises(EmptyMaskError):
        mask_box(np.zeros((4, 4), bool))


def test_box_outside_frame_is_padded_not_shifted() -> None:
    rgb = np.zeros((540, 960, 3), np.uint8)
    rgb[0:10, 0:10] = 255  # top-left corner block
    box = np.array([-50.0, -50.0, 50.0, 50.0])  # half outside; crop 1:1 at 100x100
    crop = crop_rgb(rgb, box, (100, 100))
    assert crop[:50, :50].max() == 0  # padding where the box leaves the frame
    assert crop[50:60, 50:60].min() == 255 and crop[61:, 61:].max() == 0  # block exactly where it was


def test_train_val_split_is_seeded_and_disjoint() -> None:
    tr, va = train_val_split(1147, 0.1, seed=3)
    assert len(va) == 115 and len(tr) == 1032 and not set(tr) & set(va)
    assert sorted(tr + va) == list(range(1147))
    assert train_val_split(1147, 0.1, seed=3) == (tr, va) and train_val_split(1147, 0.1, seed=4) != (tr, va)


@pytest.mark.parametrize("allocentric", [False, True])
@pytest.mark.parametrize("scale_invariant_z", [False, True])
@pytest.mark.parametrize("square", [False, True])
def test_targets_round_trip_to_the_ground_truth_pose(
    organisers_root, tmp_path, square, scale_invariant_z, allocentric
) -> None:
    split = SurgRIPESplit(organisers_root, "LND", "TRAIN")
    cfg = DataConfig(square=square, scale_invariant_z=scale_invariant_z, allocentric=allocentric)
    ds = PICODataset(split, config=cfg, cache_dir=tmp_path)
    for i in range(len(ds)):
        b = ds[i]
        R_net = b["R_crop"].double().T @ b["R"].double()  # the network's target rotation
        assert allocentric or torch.equal(b["R_crop"], torch.eye(3))
        # the batch's decoding factors and the flags decode to the same pose: the one decoding path
        kw = {"out_size": (224, 224), "scale_invariant_z": scale_invariant_z, "allocentric": allocentric}
        P = decode_pose(R_net, b["xy"].double(), b["z"].double(), b["K_full"].double(), b["box"].double(), **kw)
        P2 = compose_pose(
            R_net, b["xy"].double(), b["z"].double(), b["K_full"].double(), b["box"].double(),
            b["z_to_mm"].double(), b["R_crop"].double(),
        )  # fmt: skip
        assert torch.allclose(P, P2, atol=1e-4)
        gt = split[i].pose
        assert np.abs(P[:, 3].numpy() - gt[:, 3]).max() < 1e-3  # mm; float32 storage of xy/z
        assert math.degrees(geodesic_angle(P[:, :3], torch.from_numpy(gt[:, :3])).item()) < 1e-3


def test_item_shapes_and_crop_consistency(organisers_root, tmp_path) -> None:
    split = SurgRIPESplit(organisers_root, "LND", "TRAIN")
    ds = PICODataset(split, config=DataConfig(n_model_points=500), cache_dir=tmp_path)
    b = ds[5]
    assert b["image"].shape == (3, 224, 224) and b["image"].dtype == torch.float32
    assert b["mask"].shape == (1, 224, 224) and set(b["mask"].unique().tolist()) <= {0.0, 1.0}
    assert b["depth"].shape == (1, 224, 224) and (b["depth"] >= 0).all()
    assert b["model_points"].shape == (500, 3) and b["K"].shape == (3, 3)
    assert 0 <= b["xy"].min() and b["xy"].max() <= 1
    # Model points under the pose, projected with the crop K, land on the crop's mask.
    uv = project(transform_points(b["R"], b["pose"][:, 3], b["model_points"]), b["K"]).round().long()
    inside = (uv >= 0).all(1) & (uv < 224).all(1)
    hit = b["mask"][0][uv[inside, 1], uv[inside, 0]]
    assert inside.float().mean() > 0.99 and hit.mean() > 0.97
    # Pseudo-depth sits where the mask is, and its values are the pose's depths.
    d = b["depth"][0]
    assert ((d > 0) & (b["mask"][0] > 0)).sum() > 0.8 * (d > 0).sum()
    z = transform_points(b["R"], b["pose"][:, 3], b["model_points"])[:, 2]
    assert z.min() - 0.5 <= d[d > 0].min() and d.max() <= z.max() + 0.5


def test_multi_worker_dataloader(organisers_root, tmp_path) -> None:
    split = SurgRIPESplit(organisers_root, "LND", "TRAIN")
    ds = PICODataset(split, indices=[0, 1, 2, 3, 4, 5], cache_dir=tmp_path)
    names = []
    for batch in DataLoader(ds, batch_size=4, num_workers=2):
        assert batch["image"].shape[1:] == (3, 224, 224)
        names += batch["name"]
    assert sorted(names, key=int) == [str(i) for i in range(6)]


def test_roll_augmentation_keeps_targets_consistent(organisers_root) -> None:
    split = SurgRIPESplit(organisers_root, "LND", "TRAIN")
    s = split[2]
    rgb, mask, _, pose = roll_about_optical_axis(s.rgb, s.mask, None, s.pose, s.K, math.radians(25))
    # The rolled pose projects the model onto the rolled mask.
    pts = split.model_points
    uv = projected_pixels(pts, pose, s.K)
    ok = (uv[:, 0] >= 0) & (uv[:, 0] < 960) & (uv[:, 1] >= 0) & (uv[:, 1] < 540)
    assert mask[uv[ok, 1], uv[ok, 0]].mean() > 0.97
    assert np.allclose(pose[:, :3].T @ pose[:, :3], np.eye(3)) and pose[2, 3] == pytest.approx(s.pose[2, 3])


def test_augmented_items_still_round_trip(organisers_root, tmp_path) -> None:
    split = SurgRIPESplit(organisers_root, "LND", "TRAIN")
    aug = AugmentConfig(photometric=True, box_shift=0.1, box_scale=0.15, roll_deg=30)
    ds = PICODataset(split, config=DataConfig(augment=aug), cache_dir=tmp_path, train=True)
    torch.manual_seed(0)
    rolled = 0
    for i in range(4):
        b = ds[i]
        rolled += not torch.allclose(b["pose"], torch.from_numpy(split[i].pose).float())
        P = compose_pose(
            b["R"].double(), b["xy"].double(), b["z"].double(), b["K_full"].double(), b["box"].double(),
            b["z_to_mm"].double(), b["R_crop"].double(),
        )  # fmt: skip
        assert np.abs(P[:, 3].numpy() - b["pose"][:, 3].double().numpy()).max() < 1e-3
        uv = project(transform_points(b["R"], b["pose"][:, 3], b["model_points"]), b["K"]).round().long()
        inside = (uv >= 0).all(1) & (uv < 224).all(1)
        assert b["mask"][0][uv[inside, 1], uv[inside, 0]].mean() > 0.95
    assert rolled == 4  # the roll really changed every pose
    # A val dataset (train=False) never augments: the same item twice is identical.
    val = PICODataset(split, config=DataConfig(augment=aug), cache_dir=tmp_path, train=False)
    assert torch.equal(val[1]["image"], val[1]["image"])
    assert torch.equal(val[1]["pose"], torch.from_numpy(split[1].pose).float())


def test_crop_mask_nearest() -> None:
    m = np.zeros((540, 960), bool)
    m[200:300, 400:500] = True
    c = crop_mask(m, np.array([400.0, 200.0, 500.0, 300.0]), (50, 50))
    assert c.all()
