"""pico_dist.reports: published numbers, tables beside them (Markdown/CSV), and PNG plots."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pico_dist.metrics import PoseMetrics, pose_metrics
from pico_dist.reports import (
    RESULTS_SOURCE,
    THIS_RUN,
    ablation_table,
    error_analysis_table,
    error_decomposition_plot,
    published_ablation,
    published_error_analysis,
    published_results,
    results_table,
    split_key,
    to_markdown,
    training_curves_plot,
    write_csv,
    write_table,
)
from pico_dist.reports.tables import ABLATION_COLUMNS, ERROR_ANALYSIS_COLUMNS, RESULTS_COLUMNS

SHARED_PAPER = Path("/work/shared/paper")
K = np.array([[818.0454, 0.0, 476.3116], [0.0, 815.9985, 298.1767], [0.0, 0.0, 1.0]])


def make_metrics(n: int = 24, seed: int = 0, rot_deg: float = 6.0, trans_mm: float = 4.0) -> PoseMetrics:
    """PoseMetrics of n made-up frames: random gt poses in front of the camera, perturbed predictions."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-0.5, 0.5, (60, 3)) * np.array([12.0, 5.0, 4.0])
    R_gt = Rotation.random(n, random_state=seed).as_matrix()
    t_gt = np.column_stack([rng.uniform(-20, 20, n), rng.uniform(-10, 10, n), rng.uniform(80, 140, n)])
    dR = Rotation.from_rotvec(rng.normal(size=(n, 3)) * np.radians(rot_deg)).as_matrix()
    P_gt = np.concatenate([R_gt, t_gt[:, :, None]], axis=2)
    P_pred = np.concatenate([dR @ R_gt, (t_gt + rng.normal(size=(n, 3)) * trans_mm)[:, :, None]], axis=2)
    return pose_metrics(P_pred, P_gt, pts, 16.242301839504098, K)


@pytest.fixture(scope="module")
def ours() -> PoseMetrics:
    return make_metrics(seed=1)


@pytest.fixture(scope="module")
def baseline() -> PoseMetrics:
    return make_metrics(seed=2, rot_deg=40.0, trans_mm=15.0)


def _row(rows, **match):
    found = [r for r in rows if all(r[k] == v for k, v in match.items())]
    assert len(found) == 1, (match, found)
    return found[0]


# --------------------------------------------------------------------------------------------------------------
# published numbers


def test_published_results_are_the_papers_table_1():
    rows = published_results()
    assert len(rows) == 28
    assert {r["split"] for r in rows} == {"LND", "LND_OCC", "MBF", "MBF_OCC"}
    assert all(sum(r["split"] == s for r in rows) == 7 for s in ("LND", "LND_OCC", "MBF", "MBF_OCC"))
    pico = _row(rows, split="LND", team="PICO")
    assert (pico["trans_error_mm"], pico["rot_error_deg"], pico["add_10"]) == (6.24, 5.78, 0.12)
    assert pico["stages"] == "single"
    assert _row(rows, split="MBF_OCC", team="IGTUM")["trans_error_mm"] == 12.44
    assert all(isinstance(r[c], float) for r in rows for c in ("trans_error_mm", "rot_error_deg", "add_10"))


def test_published_ablation_and_error_analysis():
    abl = published_ablation()
    assert len(abl) == 20
    assert _row(abl, split="LND", losses="+depth")["trans_error_mm"] == 6.22
    assert _row(abl, split="MBF_OCC", losses="+seg+depth+points+projection")["rot_error_deg"] == 21.02
    err = published_error_analysis()
    assert [r["split"] for r in err] == ["LND", "LND_OCC", "MBF", "MBF_OCC"]
    lnd_occ = _row(err, split="LND_OCC")
    assert lnd_occ["spearman_z_vs_add"] == 0.978
    assert (lnd_occ["z_error_mean_mm"], lnd_occ["xy_error_mean_mm"]) == (6.09, 1.17)


def test_loaders_return_fresh_copies():
    published_results()[0]["trans_error_mm"] = -1.0
    assert published_results()[0]["trans_error_mm"] == 6.38


@pytest.mark.parametrize(
    "name, loader",
    [
        ("published_results.csv", published_results),
        ("published_ablation.csv", published_ablation),
        ("published_error_analysis.csv", published_error_analysis),
    ],
)
def test_shipped_csvs_match_shared_copies(name, loader):
    shared = SHARED_PAPER / name
    if not shared.is_file():
        pytest.skip(f"{shared} not present")
    with shared.open(newline="") as f:
        expected = list(csv.DictReader(f))
    got = loader()
    assert len(got) == len(expected)
    for g, e in zip(got, expected, strict=True):
        assert list(g) == list(e)
        for k, v in e.items():
            assert g[k] == (v if isinstance(g[k], str) else float(v)), (name, k)


# --------------------------------------------------------------------------------------------------------------
# split keys


@pytest.mark.parametrize(
    "tool, split, key",
    [
        ("LND", "TEST", "LND"),
        ("LND", "TEST_OCC", "LND_OCC"),
        ("MBF", "TEST", "MBF"),
        ("MBF", "TEST_OCC", "MBF_OCC"),
        ("XYZ", "TEST", "XYZ"),
        ("XYZ", "TEST_OCC", "XYZ_OCC"),
        ("lnd", "test_occ", "LND_OCC"),
        ("LND", "TRAIN", "LND_TRAIN"),
    ],
)
def test_split_key(tool, split, key):
    assert split_key(tool, split) == key


@pytest.mark.parametrize("tool, split", [("LND", "VAL"), ("LND", "OCC"), ("LND", ""), ("", "TEST")])
def test_split_key_rejects_unknown(tool, split):
    with pytest.raises(ValueError, match="split|tool"):
        split_key(tool, split)


# --------------------------------------------------------------------------------------------------------------
# tables


def test_results_table_lnd_test(ours, baseline):
    rows = results_table("LND", "TEST", ours, baseline)
    assert len(rows) == 9
    assert all(list(r) == list(RESULTS_COLUMNS) for r in rows)
    pub = rows[:7]
    assert all(r["source"] == RESULTS_SOURCE for r in pub)
    assert [r["team"] for r in pub] == [r["team"] for r in published_results() if r["split"] == "LND"]
    pico = _row(pub, team="PICO")
    assert (pico["trans_error_mm"], pico["rot_error_deg"], pico["add_10"], pico["stages"]) == (
        6.24,
        5.78,
        0.12,
        "single",
    )
    assert all(math.isnan(pico[c]) for c in ("n_frames", "adds_10", "proj2d_5px", "cmd5", "xy_error_mm"))
    mine, base = rows[7], rows[8]
    assert (mine["source"], mine["team"]) == (THIS_RUN, "pico_dist (this run)")
    assert (base["source"], base["team"]) == (THIS_RUN, "baseline: mean training pose")
    for row, m in ((mine, ours), (base, baseline)):
        assert row["n_frames"] == m.n_frames
        for c in RESULTS_COLUMNS[4:-1]:  # the metrics; the last column names the boxes
            assert row[c] == getattr(m, c), c


def test_results_table_without_published_rows(ours, baseline):
    rows = results_table("XYZ", "TEST_OCC", ours, baseline, ours_label="mine", baseline_label="base")
    assert [(r["source"], r["team"]) for r in rows] == [(THIS_RUN, "mine"), (THIS_RUN, "base")]
    assert len(results_table("LND", "TRAIN", ours, None)) == 1  # validation numbers never sit beside the paper's
    occ = results_table("MBF", "TEST_OCC", ours, None)
    assert len(occ) == 8
    assert _row(occ, team="IGTUM")["trans_error_mm"] == 12.44
    with pytest.raises(TypeError):
        results_table("LND", "TEST", {"trans_error_mm": 1.0}, None)


def test_markdown(ours, baseline):
    rows = results_table("LND", "TEST", ours, baseline)
    rows[0]["team"] = "A|B"
    lines = to_markdown(rows).splitlines()
    assert len(lines) == 2 + len(rows)
    assert [c.strip() for c in lines[0].strip("|").split("|")] == list(RESULTS_COLUMNS)
    assert set(lines[1].replace("|", "").replace("-", "").replace(":", "")) == set()
    cells = [c.strip() for c in lines[1 + 7].strip("|").split("|")]  # PICO row
    assert cells[1:6] == ["PICO", "single", "-", "6.24", "5.78"]
    assert cells[6] == "-"  # the paper reports no symmetry-aware rotation error
    assert cells[7] == "0.12" and cells[8] == "-"
    assert "A\\|B" in lines[2]
    mine = [c.strip() for c in lines[-2].strip("|").split("|")]
    assert mine[3] == str(ours.n_frames) and mine[4] == f"{ours.trans_error_mm:.2f}"
    assert mine[6] == f"{ours.rot_error_sym_deg:.2f}" and mine[7] == f"{ours.add_10:.2f}"
    with pytest.raises(ValueError):
        to_markdown([])


def test_csv_round_trip(tmp_path, ours, baseline):
    rows = results_table("LND", "TEST", ours, baseline)
    path = write_csv(rows, tmp_path / "sub" / "t.csv")
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        back = list(reader)
        assert reader.fieldnames == list(RESULTS_COLUMNS)
    assert len(back) == len(rows)
    for r, b in zip(rows, back, strict=True):
        for c in RESULTS_COLUMNS:
            if isinstance(r[c], str):
                assert b[c] == r[c]
            elif math.isnan(r[c]):
                assert b[c] == ""
            else:
                assert float(b[c]) == r[c]  # unrounded, exact


def test_write_table(tmp_path, ours):
    md, cs = write_table(results_table("MBF", "TEST", ours, None), tmp_path / "out" / "results.MBF")
    assert (md.name, cs.name) == ("results.MBF.md", "results.MBF.csv")
    assert md.read_text().startswith("| source |")
    assert len(cs.read_text().splitlines()) == 1 + 8


def test_ablation_table_pairs_presets_with_the_papers_rows(ours, baseline):
    results = {
        "rt+depth": {"LND": ours, "MBF_OCC": baseline},
        "full-soft": {"LND": baseline},
        "full": {"LND_TRAIN": ours},
    }
    rows = ablation_table(results, {"rt+depth": "+depth", "full": "+seg+depth+points+projection"})
    assert all(list(r) == list(ABLATION_COLUMNS) for r in rows)
    assert [(r["split"], r["preset"]) for r in rows] == [
        ("LND", "rt+depth"),
        ("LND", "full-soft"),
        ("MBF_OCC", "rt+depth"),
        ("LND_TRAIN", "full"),
    ]
    lnd = rows[0]
    assert (lnd["published_trans_error_mm"], lnd["published_rot_error_deg"]) == (6.22, 11.06)
    assert (lnd["trans_error_mm"], lnd["rot_error_deg"], lnd["losses"]) == (
        ours.trans_error_mm,
        ours.rot_error_deg,
        "+depth",
    )
    assert (rows[2]["published_trans_error_mm"], rows[2]["published_rot_error_deg"]) == (15.84, 23.54)
    assert rows[2]["trans_error_mm"] == baseline.trans_error_mm
    for r in rows[1], rows[3]:  # no paper row for this preset / split key
        assert math.isnan(r["published_trans_error_mm"]) and math.isnan(r["published_rot_error_deg"])
    assert "| - | - |" in to_markdown(rows).splitlines()[3]
    default = ablation_table({"rt": {"MBF": ours}})  # the default preset -> label map
    assert default[0]["published_trans_error_mm"] == 9.01
    with pytest.raises(ValueError, match="Table 2"):
        ablation_table(results, {"rt+depth": "+dept"})
    with pytest.raises(ValueError):
        ablation_table({}, {})


def test_error_analysis_table(ours, baseline):
    rows = error_analysis_table({"LND_OCC": ours, "XYZ": baseline})
    assert all(list(r) == list(ERROR_ANALYSIS_COLUMNS) for r in rows)
    occ, other = rows
    assert occ["published_spearman_z_vs_add"] == 0.978 and occ["published_xy_error_mean_mm"] == 1.17
    assert (occ["z_error_mean_mm"], occ["xy_error_mean_mm"]) == (ours.z_error_mm, ours.xy_error_mm)
    assert (occ["spearman_z_vs_add"], occ["spearman_xy_vs_add"]) == (ours.spearman_z_add, ours.spearman_xy_add)
    assert math.isnan(other["published_z_error_mean_mm"])
    md = to_markdown(rows)
    assert "0.978" in md  # correlations printed with the paper's 3 decimals
    with pytest.raises(ValueError):
        error_analysis_table({})


# --------------------------------------------------------------------------------------------------------------
# plots


@pytest.mark.parametrize("n", [1, 3])
def test_error_decomposition_plot(tmp_path, ours, baseline, n):
    import matplotlib.image as mpimg

    per_split = dict(list({"LND": ours, "LND_OCC": baseline, "MBF": ours}.items())[:n])
    path = error_decomposition_plot(per_split, tmp_path / "fig" / "err.png")
    assert path.is_file() and path.stat().st_size > 1000
    img = mpimg.imread(path)
    assert img.shape[:2] == (480, 480 * n)
    assert img[..., :3].std() > 0.01  # something was drawn


def test_error_decomposition_plot_rejects_bad_input(tmp_path, ours):
    with pytest.raises(ValueError):
        error_decomposition_plot({}, tmp_path / "x.png")
    with pytest.raises(TypeError):
        error_decomposition_plot({"LND": ours.as_dict()}, tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()


def test_training_curves_plot(tmp_path):
    import matplotlib.image as mpimg

    history = {
        "train/loss": [3.0, 2.0, 1.5, 1.2],
        "val/loss": [3.2, 2.5, float("nan"), 1.9],
        "val/trans_error_mm": [30.0, 20.0, 15.0, 16.0],
        "val/add_10": [0.0, 0.05, 0.1, 0.12],
    }
    path = training_curves_plot(history, tmp_path / "curves.png")
    assert mpimg.imread(path).shape[:2] == (2 * 360, 3 * 480)  # 4 series -> 2 rows x 3 columns
    with pytest.raises(ValueError):
        training_curves_plot({}, tmp_path / "y.png")
    with pytest.raises(ValueError, match="val/loss"):
        training_curves_plot({"val/loss": []}, tmp_path / "y.png")
