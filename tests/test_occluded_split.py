"""The synthetic TEST_OCC split (`pico_dist.synth.occluders`): every occluded frame hides the share of the joint its
profile promises, the calibrated ``surgripe`` profile keeps the joint in one piece with its box, ``harsh`` is the
older split, TRAIN and TEST do not depend on the profile, and the hidden share recorded per frame (occlusion.csv)
is the mask's, read back by the checks and summarised by ``pico-dist data-summary``."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from helpers import one_worker
from hypothesis import given, settings
from hypothesis import strategies as st

from pico_dist.cli import main
from pico_dist.data.summary import OCCLUSION_FILE, read_occlusion_table, summarise
from pico_dist.data.surgripe import DataError, SurgRIPESplit
from pico_dist.data.validate import check_dataset
from pico_dist.detect.boxes import box_iou
from pico_dist.detect.data import tight_mask_box
from pico_dist.synth.generator import MIN_UNOCCLUDED_VISIBLE, generate_dataset, render_frame
from pico_dist.synth.occluders import (
    DEFAULT_OCCLUSION,
    OCCLUDER_KINDS,
    OCCLUSION_PROFILES,
    OcclusionProfile,
    box_iou_px,
    main_piece_share,
    occlusion_profile,
)

pytestmark = one_worker(__name__)  # its module-scoped fixture is built once

COUNTS = {"TRAIN": 2, "TEST": 2, "TEST_OCC": 4}
ARRAYS = ("image_bgr", "mask", "pose", "depth")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return generate_dataset(tmp_path_factory.mktemp("occ") / "data", ("LND",), COUNTS, seed=0, progress=False)


def hidden_share(mask: np.ndarray, depth: np.ndarray) -> float:
    """1 - visible mask pixels / pixels of the joint alone (depth > 0), from the written files."""
    return 1.0 - float(np.count_nonzero(mask) / np.count_nonzero(depth > 0))


# --------------------------------------------------------------------------------------- the same as today

# Frames as the generator rendered them before occlusion profiles existed (seed 0): pose, visible mask pixels, the
# mask's box (x0, y0, x1, y1 inclusive), the image's mean value; and TEST_OCC frame 0's visible fraction and occluder.
TODAY = {
    ("LND", "TRAIN", 0): (
        [[0.337807661, -0.890226838, -0.305584951, 5.345414204], [0.204843578, 0.38642501, -0.899285728, -0.861676541],
         [0.918653957, 0.241188494, 0.312894579, 104.995890879]],
        3410, [481, 212, 540, 312], 88.25464184670781,
    ),
    ("MBF", "TEST", 1): (
        [[0.577761575, 0.687232729, 0.440343887, -11.128288164],
         [-0.534894862, 0.726304611, -0.431704875, -18.472025826],
         [-0.616505515, 0.013884806, 0.787228151, 113.434741085]],
        2461, [308, 123, 398, 175], 95.1716891718107,
    ),
    ("LND", "TEST_OCC", 0): (
        [[0.77627913, -0.616408596, -0.132027098, 5.694440771], [0.225545966, 0.467157058, -0.854922979, 18.957055783],
         [0.588659264, 0.633880688, 0.501672747, 110.219850731]],
        2212, [499, 360, 539, 457], 68.97928433641975,
    ),
}  # fmt: skip


@pytest.mark.parametrize("key", list(TODAY), ids=["-".join(map(str, k)) for k in TODAY])
def test_train_test_and_the_harsh_split_are_todays_frames(key) -> None:
    tool, split, index = key
    frame = render_frame(tool, split, index, 0, occlusion="harsh")
    pose, n_visible, box, mean = TODAY[key]
    ys, xs = np.nonzero(frame.mask)
    np.testing.assert_allclose(frame.pose, pose, atol=1e-8)
    assert np.count_nonzero(frame.mask) == n_visible and [xs.min(), ys.min(), xs.max(), ys.max()] == box
    assert float(frame.image_bgr.mean()) == pytest.approx(mean, abs=1e-3)
    if split == "TEST_OCC":
        assert frame.info["occluder"] == "flap" and frame.info["visible_fraction"] == pytest.approx(0.72052117)


@pytest.mark.parametrize("tool, split, index", [("LND", "TRAIN", 1), ("MBF", "TEST", 0)])
def test_the_profile_does_not_change_train_or_test_frames(tool, split, index) -> None:
    a = render_frame(tool, split, index, 3, occlusion="surgripe")
    b = render_frame(tool, split, index, 3, occlusion="harsh")
    assert all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ARRAYS) and a.info == b.info
    assert a.info["occluder"] is None and a.info["visible_fraction"] >= MIN_UNOCCLUDED_VISIBLE


# ------------------------------------------------------------------------------------ the profiles' promises


@pytest.mark.parametrize("name", list(OCCLUSION_PROFILES))
def test_every_occluded_frame_hides_what_its_profile_promises(name) -> None:
    profile = occlusion_profile(name)
    allowed = {k for k, p in zip(OCCLUDER_KINDS, profile.kind_odds, strict=True) if p > 0}
    lo, hi = profile.hidden_range
    for index in range(5):
        frame = render_frame("LND", "TEST_OCC", index, 7, occlusion=name)
        share = hidden_share(frame.mask, frame.depth)
        assert lo - 1e-9 <= share <= hi + 1e-9 and share == pytest.approx(1.0 - frame.info["visible_fraction"])
        assert frame.info["occluder"] in allowed
        visible, alone = frame.mask > 0, frame.depth > 0
        assert not (visible & ~alone).any()
        if name == "surgripe":  # the instrument stays in one piece and keeps its box (the detector can find it)
            ys, xs = np.nonzero(visible)
            assert main_piece_share(np.stack([xs, ys], 1)) >= profile.min_main_piece
            assert box_iou(tight_mask_box(visible), tight_mask_box(alone)) >= profile.min_box_iou


def test_the_calibrated_profile_is_milder_than_the_harsh_one() -> None:
    surgripe, harsh = OCCLUSION_PROFILES["surgripe"], OCCLUSION_PROFILES["harsh"]
    assert DEFAULT_OCCLUSION == "surgripe"
    assert harsh.hidden_range == pytest.approx((0.22, 0.58))  # the split as it was: 42-78 % visible
    assert surgripe.hidden_range[1] < harsh.hidden_range[1] and surgripe.hidden_range[0] > 0.0
    assert surgripe.kind_odds[OCCLUDER_KINDS.index("shaft")] == 0.0 < harsh.kind_odds[OCCLUDER_KINDS.index("shaft")]
    assert surgripe.blob_size[1] < harsh.blob_size[1]


# ----------------------------------------------------------------------------------------- the table on disk


def test_the_table_holds_each_frames_hidden_share_from_its_mask(dataset: Path) -> None:
    promised = OCCLUSION_PROFILES[DEFAULT_OCCLUSION].hidden_range
    for split, n in COUNTS.items():
        d = dataset / "LND" / split
        table = read_occlusion_table(d)
        assert table is not None and len(table.occluder) == n
        for i in range(n):
            mask = cv2.imread(str(d / "mask" / f"{i}.png"), cv2.IMREAD_UNCHANGED)
            share = hidden_share(mask, np.load(d / "depth" / f"{i}.npy"))
            assert table.hidden_share[i] == pytest.approx(share, abs=1e-6)
            if split == "TEST_OCC":
                assert promised[0] - 1e-6 <= table.hidden_share[i] <= promised[1] + 1e-6
                assert table.occluder[i] in OCCLUDER_KINDS
            else:  # TRAIN stays unoccluded, as in SurgRIPE: only the own shaft may hide a little
                assert table.occluder[i] == "none" and table.hidden_share[i] <= 1.0 - MIN_UNOCCLUDED_VISIBLE + 1e-6
    info = json.loads((dataset / "synth.json").read_text())["occlusion"]
    assert info["profile"] == DEFAULT_OCCLUSION and info["hidden_range"] == pytest.approx(promised)


def test_the_reader_and_check_data_accept_the_table(dataset: Path) -> None:
    reports = check_dataset(dataset)
    assert [r.problems for r in reports] == [[]] * len(COUNTS)
    assert len(SurgRIPESplit(dataset, "LND", "TEST_OCC")) == COUNTS["TEST_OCC"]


def test_data_summary_prints_the_hidden_share_per_split(dataset: Path) -> None:
    text = summarise(dataset, symmetry=False)
    lines = text.splitlines()
    title = next(i for i, line in enumerate(lines) if line.startswith("hidden share of the joint per frame"))
    rows = {line.split()[1]: line.split() for line in lines[title + 3 : title + 3 + len(COUNTS)]}
    for split, n in COUNTS.items():
        shares = read_occlusion_table(dataset / "LND" / split).hidden_share
        assert rows[split][:3] == ["LND", split, str(n)]
        values = [float(v) for v in rows[split][3:8]]  # min, quartiles, max
        assert values == pytest.approx(np.quantile(shares, [0, 0.25, 0.5, 0.75, 1]), abs=6e-4)
    assert "TEST_OCC occlusion profile surgripe: 5%-25% of the joint hidden" in text


def test_a_malformed_table_is_named(tmp_path: Path) -> None:
    (tmp_path / OCCLUSION_FILE).write_text("frame,hidden_share,occluder\n0,0.1,flap\n2,0.2,blood\n")
    with pytest.raises(DataError, match=rf"{OCCLUSION_FILE}:3: expected frame 1"):
        read_occlusion_table(tmp_path)
    (tmp_path / OCCLUSION_FILE).write_text("frame;hidden\n")
    with pytest.raises(DataError, match="expected the header"):
        read_occlusion_table(tmp_path)
    assert read_occlusion_table(tmp_path / "nothing") is None


def test_bad_profiles_are_named() -> None:
    with pytest.raises(ValueError, match=r"unknown occlusion profile 'soft'.*'surgripe', 'harsh'"):
        occlusion_profile("soft")
    with pytest.raises(ValueError, match="unknown occlusion profile"):
        generate_dataset("/nonexistent", ("LND",), {"TEST_OCC": 1}, occlusion="soft", progress=False)
    with pytest.raises(ValueError, match="visible_range"):
        OcclusionProfile("x", (0.8, 0.85), (0, 0.5, 0.5), (0.1, 0.2), True, 0.0, 0.0)
    with pytest.raises(ValueError, match="kind_odds"):
        OcclusionProfile("x", (0.5, 0.9), (0, 0.5, 0.6), (0.1, 0.2), True, 0.0, 0.0)


def test_the_synth_command_takes_the_profile(tmp_path: Path) -> None:
    out = tmp_path / "d"
    argv = ["synth", "--out", str(out), "--tools", "LND", "--train", "1", "--test", "0", "--test-occ", "2"]
    assert main([*argv, "--occlusion", "harsh"]) == 0
    assert json.loads((out / "synth.json").read_text())["occlusion"]["profile"] == "harsh"
    lo, hi = OCCLUSION_PROFILES["harsh"].hidden_range
    assert all(lo - 1e-6 <= s <= hi + 1e-6 for s in read_occlusion_table(out / "LND" / "TEST_OCC").hidden_share)


# ---------------------------------------------------------------------------------------- the pixel geometry

pixel_sets = st.lists(st.tuples(st.integers(0, 60), st.integers(0, 40)), min_size=1, max_size=40, unique=True)


@settings(max_examples=80, deadline=None)
@given(a=pixel_sets, b=pixel_sets)
def test_box_iou_of_pixel_sets_is_the_iou_of_their_tight_boxes(a, b) -> None:
    def mask(px):
        m = np.zeros((41, 61), bool)
        m[[y for _, y in px], [x for x, _ in px]] = True
        return m

    expected = box_iou(tight_mask_box(mask(a)), tight_mask_box(mask(b)))
    assert box_iou_px(np.array(a), np.array(b)) == pytest.approx(float(expected))


@settings(max_examples=40, deadline=None)
@given(w1=st.integers(1, 8), h1=st.integers(1, 8), w2=st.integers(1, 8), h2=st.integers(1, 8), gap=st.integers(2, 5))
def test_the_main_piece_is_the_largest_connected_one(w1, h1, w2, h2, gap) -> None:
    one = [(x, y) for x in range(w1) for y in range(h1)]
    two = [(x + w1 + gap - 1, y) for x in range(w2) for y in range(h2)]  # at least one empty column between
    assert main_piece_share(np.array(one)) == 1.0
    assert main_piece_share(np.array(one + two)) == pytest.approx(max(len(one), len(two)) / (len(one) + len(two)))
