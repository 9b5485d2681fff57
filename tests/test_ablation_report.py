"""The ablation report: the hierarchical paired bootstrap on cases with a known answer, the verdict rule on
constructed intervals and on the paper's own numbers, the report's files, and the report rebuilt from MLflow alone
(a real `mlflow server`, runs written with MlflowClient as a sweep's trials write them; no Ray, no training)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers import REPORT_FILES

from pico_dist.reports.ablation import ablation_report, contrast_result, headline_box, report_markdown
from pico_dist.reports.bootstrap import Interval, bootstrap_means, hierarchical_intervals
from pico_dist.reports.tables import write_csv
from pico_dist.reports.verdict import (
    CLAIMS,
    NOT_RESOLVED,
    REFUTED,
    REPRODUCED,
    ContrastResult,
    decide,
    difference,
    interaction,
    verdict,
    verdicts,
)
from pico_dist.sweep.report import (
    frames_file_key,
    read_frames_csv,
    record,
    records_from_mlflow,
    records_from_trials,
    write_report,
)

METRICS = ("trans_error_mm", "rot_error_deg", "rot_error_sym_deg", "add_10")
PRESETS = ("rt", "rt+seg", "rt+depth", "rt+seg+depth", "full", "full-soft")
#: The paper's Table 2 (trans mm, rot °), and full-soft made up.
PAPER = {
    "LND": {
        "rt": (7.49, 18.89),
        "rt+seg": (9.98, 11.11),
        "rt+depth": (6.22, 11.06),
        "rt+seg+depth": (7.31, 10.24),
        "full": (6.24, 5.78),
        "full-soft": (6.5, 6.0),
    },
    "LND_OCC": {
        "rt": (13.28, 11.63),
        "rt+seg": (10.05, 17.61),
        "rt+depth": (8.36, 14.31),
        "rt+seg+depth": (11.93, 10.74),
        "full": (8.87, 13.46),
        "full-soft": (9.0, 13.0),
    },
}


def make_records(
    offsets=PAPER,
    seeds=(0, 1, 2),
    n: int = 40,
    box: str = "detector",
    own_noise: float = 0.0,
    frames: bool = True,
    seed: int = 0,
) -> list[dict]:
    """Trials of tool LND: per frame, trans/rot = the preset's offset (``offsets[key][preset]``) + a noise shared by
    every preset of a seed (+ ``own_noise`` × noise of the run's own); the same pass flags for every preset; mask
    boxes 1 mm / 1° better. Each run lists its frames in another order."""
    rng = np.random.default_rng(seed)
    names = [f"{i:06d}" for i in range(n)]
    shared = {(s, k): (rng.normal(0, 2, (n, 2)), (rng.random(n) < 0.4).astype(float)) for s in seeds for k in offsets}
    out = []
    for preset in offsets["LND"]:
        for s in seeds:
            cols = {"detector": {}, "mask": {}} if box == "detector" else {"mask": {}}
            for key, table in offsets.items():
                noise, passed = shared[(s, key)]
                values = np.asarray(table[preset]) + noise + own_noise * rng.normal(size=(n, 2))
                for b, shift in (("detector", 0.0), ("mask", -1.0)):
                    if b in cols:
                        order = rng.permutation(n)
                        v = values[order] + shift
                        cols[b][key] = {"name": [names[i] for i in order], "trans_error_mm": v[:, 0].tolist()}
                        cols[b][key] |= {
                            "rot_error_deg": v[:, 1].tolist(),
                            "rot_error_sym_deg": (0.8 * v[:, 1]).tolist(),
                        }
                        cols[b][key]["add_10"] = passed[order].tolist()
            metrics = {
                f"{'test' if b == box else 'test_mask'}/{k}/{m}": float(np.mean(c[m]))
                for b, per_key in cols.items()
                for k, c in per_key.items()
                for m in METRICS
            }
            kept = cols if frames else None
            out.append(record(preset, "LND", s, metrics, None, "TERMINATED", box_source=box, frames=kept))
    return out


def by_claim(report: dict, box: str, split: str) -> dict[str, dict]:
    return {v["claim"]: v for v in report["verdicts"][box] if v["split"] == split}


# ------------------------------------------------------------------------------------------- the bootstrap


def test_a_constant_paired_difference_gives_a_point_interval() -> None:
    """Every preset of a seed shares the frame noise, so every difference is the same on every frame: the interval
    is that difference, with the frames paired by name (each run lists them in another order)."""
    recs = make_records(n=30)
    got = contrast_result(recs, difference("rt+seg", "rt"), "LND", "LND", "detector", draws=2000)
    trans, rot, add = (got.intervals[m] for m in ("trans_error_mm", "rot_error_deg", "add_10"))
    for iv, d in ((trans, 9.98 - 7.49), (rot, 11.11 - 18.89), (add, 0.0)):
        assert iv.low == pytest.approx(d, abs=1e-9) and iv.high == pytest.approx(d, abs=1e-9)
        assert iv.estimate == pytest.approx(d, abs=1e-9)
    assert (got.n_seeds, got.n_frames, got.basis) == (3, 30, "3 seeds × 30 frames")


def test_the_interval_width_matches_normal_theory_when_seeds_do_not_differ() -> None:
    rng = np.random.default_rng(3)
    n, sigma = 400, 2.0
    x = rng.normal(1.0, sigma, size=(n, 1))
    s = x.std()  # the bootstrap resamples the sample: its spread, not sigma
    (one,) = hierarchical_intervals([x], draws=10_000, seed=0)
    assert one.high - one.low == pytest.approx(2 * 1.96 * s / math.sqrt(n), rel=0.05)
    assert one.low < x.mean() < one.high
    (three,) = hierarchical_intervals([x, x, x], draws=10_000, seed=0)  # three seeds that agree exactly
    assert three.high - three.low == pytest.approx(2 * 1.96 * s / math.sqrt(3 * n), rel=0.05)


def test_the_interval_covers_the_true_difference_about_95_percent_of_the_time() -> None:
    """5 seeds, each with its own offset (sd sigma/sqrt(n)), 50 frames each: the truth is inside the interval in
    about 95% of 300 simulated sweeps (this case; with 3 seeds whose offsets dominate, the interval is narrower)."""
    rng = np.random.default_rng(0)
    truth, n, sigma, hits, runs = 0.5, 50, 1.0, 0, 300
    for r in range(runs):
        per_seed = [truth + rng.normal(0, sigma / math.sqrt(n)) + rng.normal(0, sigma, (n, 1)) for _ in range(5)]
        (iv,) = hierarchical_intervals(per_seed, draws=1000, seed=r)
        hits += iv.low <= truth <= iv.high
    assert 0.92 <= hits / runs <= 0.985, hits / runs


def test_the_bootstrap_is_seeded_and_checks_its_input() -> None:
    rng = np.random.default_rng(1)
    per_seed = [rng.normal(size=(20, 2)), rng.normal(size=(25, 2))]  # seeds may hold different frame counts
    a, b = bootstrap_means(per_seed, draws=500, seed=7), bootstrap_means(per_seed, draws=500, seed=7)
    assert a.shape == (500, 2) and np.array_equal(a, b)
    assert not np.array_equal(a, bootstrap_means(per_seed, draws=500, seed=8))
    with pytest.raises(ValueError, match="at least one seed"):
        bootstrap_means([])
    with pytest.raises(ValueError, match="values per frame"):
        bootstrap_means([np.zeros((3, 2)), np.zeros((3, 1))])
    with pytest.raises(ValueError, match="non-finite"):
        bootstrap_means([np.array([[1.0], [math.nan]])])


# ---------------------------------------------------------------------------------------------- the verdicts


def test_the_rule() -> None:
    assert decide([-1, -1], -1) == REPRODUCED
    assert decide([-1, 0], -1) == NOT_RESOLVED
    assert decide([-1, 1], -1) == REFUTED  # one interval on the other side refutes
    assert decide([0, 1], 1) == NOT_RESOLVED
    assert decide([], 1) == NOT_RESOLVED
    assert (Interval(0, 0.1, 2).sign(), Interval(0, -2, -0.1).sign(), Interval(0, -1, 1).sign()) == (1, -1, 0)
    assert Interval(0.0, math.nan, math.nan).sign() == 0  # no interval: never decides


def result(c, **intervals) -> ContrastResult:
    return ContrastResult(c, {m: Interval((lo + hi) / 2, lo, hi) for m, (lo, hi) in intervals.items()}, 3, 40, "x")


PUB = {p: {"trans_error_mm": t, "rot_error_deg": r} for p, (t, r) in PAPER["LND"].items() if p != "full-soft"}
PUB_OCC = {p: {"trans_error_mm": t, "rot_error_deg": r} for p, (t, r) in PAPER["LND_OCC"].items() if p != "full-soft"}
CLAIM = {c.id: c for c in CLAIMS}


@pytest.mark.parametrize(
    ("interval", "outcome"), [((-3.0, -1.0), REPRODUCED), ((1.0, 2.0), REFUTED), ((-1.0, 1.0), NOT_RESOLVED)]
)
def test_segmentation_improves_rotation(interval, outcome) -> None:
    c = difference("rt+seg", "rt")
    v = verdict(CLAIM["seg_improves_rotation"], "LND", {c: result(c, rot_error_deg=interval)}, PUB)
    assert v.outcome == outcome and "Δrot(rt+seg − rt)" in v.numbers and v.paper_shows is True
    missing = verdict(CLAIM["seg_improves_rotation"], "LND", {}, PUB)
    assert missing.outcome == NOT_RESOLVED and "not computed" in missing.numbers
    assert verdict(CLAIM["seg_improves_rotation"], "LND_OCC", {}, PUB_OCC).paper_shows is False  # 11.63 -> 17.61
    assert verdict(CLAIM["seg_improves_rotation"], "XYZ", {}, {}).paper_shows is None


def test_depth_lowest_translation_needs_every_other_row_above_it() -> None:
    others = ("rt", "rt+seg", "rt+seg+depth", "full")
    above = {difference(p, "rt+depth"): result(difference(p, "rt+depth"), trans_error_mm=(0.2, 1.0)) for p in others}
    claim = CLAIM["depth_lowest_translation"]
    assert verdict(claim, "LND", above, PUB).outcome == REPRODUCED
    c = difference("full", "rt+depth")
    assert verdict(claim, "LND", {**above, c: result(c, trans_error_mm=(-0.3, 0.4))}, PUB).outcome == NOT_RESOLVED
    assert verdict(claim, "LND", {**above, c: result(c, trans_error_mm=(-0.9, -0.1))}, PUB).outcome == REFUTED
    del above[c]  # a row that did not run: never "lowest"
    assert verdict(claim, "LND", above, PUB).outcome == NOT_RESOLVED


def test_the_metrics_checked_are_those_the_papers_table_shows() -> None:
    """Not additive: on LND the paper's interaction is +6.96° in rotation, −1.40 mm in translation; on LND occluded
    −9.55° and +6.80 mm. full vs seg+depth on LND occluded: better in translation only."""
    c = interaction("rt+seg+depth", "rt+seg", "rt+depth", "rt")
    res = {c: result(c, rot_error_deg=(0.5, 2.0), trans_error_mm=(-2.0, -0.5))}
    lnd = verdict(CLAIM["seg_depth_not_additive"], "LND", res, PUB)
    assert lnd.outcome == REPRODUCED and "Δrot" in lnd.numbers and "Δtrans" not in lnd.numbers
    occ = verdict(CLAIM["seg_depth_not_additive"], "LND_OCC", res, PUB_OCC)
    assert occ.outcome == REFUTED and "Δtrans" in occ.numbers and "Δrot" not in occ.numbers
    unknown = verdict(CLAIM["seg_depth_not_additive"], "XYZ", res, {})  # no published row: both metrics
    assert unknown.outcome == REFUTED and "Δrot" in unknown.numbers and "Δtrans" in unknown.numbers
    f = difference("full", "rt+seg+depth")
    better = {f: result(f, rot_error_deg=(1.0, 2.0), trans_error_mm=(-2.0, -1.0))}
    assert verdict(CLAIM["full_improves_on_seg_depth"], "LND_OCC", better, PUB_OCC).outcome == REPRODUCED
    assert verdict(CLAIM["full_improves_on_seg_depth"], "LND", better, PUB).outcome == REFUTED


def test_the_papers_own_numbers_as_data_give_what_its_table_shows() -> None:
    """With no noise of a run's own, every interval is a point: each verdict is what the paper's table shows on
    that split (reproduced where it shows the claim, refuted where it shows the opposite)."""
    report = ablation_report(make_records(n=20), draws=500)
    for split in ("LND", "LND_OCC"):
        for box in ("detector", "mask"):
            for v in by_claim(report, box, split).values():
                assert v["outcome"] == (REPRODUCED if v["paper_shows"] else REFUTED), v
    occ = by_claim(report, "detector", "LND_OCC")
    assert occ["seg_improves_rotation"]["outcome"] == REFUTED and occ["full_best_rotation"]["outcome"] == REFUTED
    assert occ["full_improves_on_seg_depth"]["outcome"] == REPRODUCED  # translation only, as the paper says
    assert len(verdicts("LND", {}, PUB)) == len(CLAIMS)


def test_seg_depth_interaction_is_bootstrapped_jointly() -> None:
    """rt+seg+depth made 2° worse in rotation than the sum of the two gains: the interaction's interval is that,
    with each run's own noise it still excludes 0 (same resampled seeds and frames for the four presets)."""
    t = {k: dict(v) for k, v in PAPER.items()}
    for k in t:
        rt, seg, depth = (np.asarray(t[k][p]) for p in ("rt", "rt+seg", "rt+depth"))
        t[k]["rt+seg+depth"] = tuple(seg + depth - rt + (0.0, 2.0))
    c = interaction("rt+seg+depth", "rt+seg", "rt+depth", "rt")
    exact = contrast_result(make_records(t, n=30), c, "LND", "LND", "detector", draws=1000)
    assert exact.intervals["rot_error_deg"].low == pytest.approx(2.0) == exact.intervals["rot_error_deg"].high
    assert exact.intervals["trans_error_mm"].estimate == pytest.approx(0.0, abs=1e-9)
    noisy = contrast_result(make_records(t, n=200, own_noise=1.0), c, "LND", "LND", "detector", draws=2000)
    assert 0 < noisy.intervals["rot_error_deg"].low < 2.0 < noisy.intervals["rot_error_deg"].high


# ----------------------------------------------------------------------------------------------- the report


def test_one_seed_gives_an_interval_over_frames_only() -> None:
    report = ablation_report(make_records(seeds=(0,), own_noise=1.0), draws=500)
    row = next(r for r in report["tables"]["detector"] if (r["split"], r["preset"]) == ("LND", "rt+seg"))
    assert row["d_basis"] == "1 seed × 40 frames (frames only: one seed)"
    assert row["d_rot_error_deg_low"] < row["d_rot_error_deg"] < row["d_rot_error_deg_high"]
    assert "frames only: one seed" in report_markdown(report)


def test_without_per_frame_errors_only_the_seeds_are_resampled() -> None:
    report = ablation_report(make_records(frames=False, own_noise=1.0), draws=500)
    row = next(r for r in report["tables"]["detector"] if (r["split"], r["preset"]) == ("LND", "rt+seg"))
    assert row["d_basis"] == "3 seeds (seed means only: no per-frame errors)" and row["d_seeds"] == 3
    one = ablation_report(make_records(seeds=(0,), frames=False), draws=500)
    row = next(r for r in one["tables"]["detector"] if (r["split"], r["preset"]) == ("LND", "rt+seg"))
    assert math.isnan(row["d_rot_error_deg_low"]) and row["d_basis"].endswith("no interval")
    assert all(v["outcome"] == NOT_RESOLVED for v in one["verdicts"]["detector"])


def test_the_headline_box_source() -> None:
    det, mask = make_records(n=10), make_records(n=10, box="mask")
    assert headline_box(det) == ("detector", None) and headline_box(mask) == ("mask", None)
    box, note = headline_box(det[:6] + mask[6:])
    assert box == "mask" and "differ" in note
    md = report_markdown(ablation_report(mask, draws=200))
    assert "no detector boxes" in md and "mask boxes beside" not in md and "mask boxes: " not in md
    report = ablation_report(det, draws=200)
    assert report["boxes"] == ["detector", "mask"] and report["headline"] == "detector"


def test_the_markdown_names_its_boxes_failures_and_timings() -> None:
    recs = make_records(n=20, own_noise=0.5)
    recs[3] = record("rt+seg", "LND", 0, {}, "NonFiniteLossError: loss is nan | inf", "ERROR")
    recs = [r for r in recs if not (r["preset"] == "rt+seg" and r["seed"] == 0 and not r["error"])]
    md = report_markdown(ablation_report(recs, draws=300, timings={"synth_s": 90.0, "grid_s": 3600.0}))
    assert "### LND (TEST): detector boxes (the paper's test-time protocol), mask boxes beside" in md
    assert "### LND_OCC (TEST_OCC): detector boxes" in md and "## Difference from rt, 95% CI" in md
    assert "Δrot vs rt" in md and "published Δtrans / Δrot vs rt" in md
    assert "1 failed: NonFiniteLossError: loss is nan \\| inf" in md and "rt+seg LND seed 0" in md
    assert "| grid | 3600 | 60.0 |" in md and "| total | 3690 | 61.5 |" in md
    assert "not in it: MBF, MBF_OCC" in md and "**reproduced**" in md


def test_runs_on_different_frames_cannot_be_paired() -> None:
    recs = make_records(n=10)
    recs[0]["frames"]["detector"]["LND"]["name"][0] = "other"
    with pytest.raises(ValueError, match="different frames"):
        ablation_report(recs, draws=100)


def test_write_report_writes_strict_json_csv_and_a_plot(tmp_path) -> None:
    files = write_report(make_records(n=15, own_noise=0.5), tmp_path / "out", draws=300, timings={"grid_s": 10.0})
    assert tuple(f.name for f in files) == REPORT_FILES

    def no_nan(name):
        raise AssertionError(f"{name} in strict JSON")

    report = json.loads((tmp_path / "out" / "ablation_report.json").read_text(), parse_constant=no_nan)
    assert report["timings"] == {"grid_s": 10.0} and report["bootstrap"]["draws"] == 300
    verdicts_json = json.loads((tmp_path / "out" / "ablation_verdicts.json").read_text(), parse_constant=no_nan)
    assert len(verdicts_json) == 2 * 2 * len(CLAIMS) and {v["boxes"] for v in verdicts_json} == {"detector", "mask"}
    csv_rows = (tmp_path / "out" / "ablation.csv").read_text().splitlines()
    assert len(csv_rows) == 1 + 2 * 2 * len(PRESETS) and "d_rot_error_deg_low" in csv_rows[0]
    assert (tmp_path / "out" / "ablation.png").stat().st_size > 10_000


def test_the_report_modules_import_no_torch() -> None:
    code = (
        "import sys, pico_dist.reports.ablation, pico_dist.reports.verdict, pico_dist.sweep.report; "
        "bad = [m for m in ('torch', 'matplotlib', 'mlflow', 'ray') if m in sys.modules]; assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# ---------------------------------------------------------------------------------- trials.json and MLflow


def write_sweep(sweep: Path, recs: list[dict]) -> list[dict]:
    """A sweep folder as the driver and the trials leave it: trials.json rows, each trial's summary.json and
    eval/frames_<box>_<key>.csv (columns as evaluation writes them: name, frame, the errors, flags as 0/1)."""
    rows = []
    for i, r in enumerate(recs):
        trial_id = f"trial_{i:03d}"
        trial = sweep / "trials" / trial_id
        (trial / "eval").mkdir(parents=True)
        (trial / "summary.json").write_text(json.dumps({"box_source": r["box_source"]}))
        for box, per_key in r["frames"].items():
            for key, cols in per_key.items():
                table = [
                    {"name": name, "frame": j, **{m: cols[m][j] for m in METRICS if m != "add_10"}}
                    | {"add_10": int(cols["add_10"][j])}
                    for j, name in enumerate(cols["name"])
                ]
                write_csv(table, trial / "eval" / f"frames_{box}_{key}.csv")
        metrics = {f"test/{k}/{m}": v for k, ms in r["metrics"].items() for m, v in ms.items()}
        metrics |= {f"test_mask/{k}/{m}": v for k, ms in r["metrics_mask"].items() for m, v in ms.items()}
        params = {"loss.preset": r["preset"], "data.tool": r["tool"], "train.seed": r["seed"]}
        path = str(sweep / "tune" / "ablation" / trial_id)
        rows.append(
            {"trial_id": trial_id, "params": params, "status": r["status"], "error": r["error"]}
            | {"metrics": {**metrics, "done_epochs": 2.0}, "path": path}
        )
    (sweep / "trials.json").write_text(json.dumps(rows))
    return rows


def test_records_from_trials_read_the_trial_folders(tmp_path) -> None:
    recs = make_records(n=8, seeds=(0, 1), own_noise=1.0)
    rows = write_sweep(tmp_path / "sweep", recs)
    assert records_from_trials(rows, tmp_path / "sweep") == recs  # frames through CSV: floats round-trip exactly
    assert records_from_trials(rows) == recs  # the trial folders found from Tune's trial paths
    assert frames_file_key("frames_detector_LND_OCC.csv") == ("detector", "LND_OCC")
    assert frames_file_key("frames_other_LND.csv") is None and frames_file_key("results.LND.csv") is None
    bad = tmp_path / "frames_mask_LND.csv"
    bad.write_text("name,frame,trans_error_mm\n000000,0,1.0\n")
    with pytest.raises(ValueError, match="frames_mask_LND.csv: per-frame errors lack"):
        read_frames_csv(bad)


@pytest.fixture
def mlflow_uri(shared_mlflow) -> str:
    return shared_mlflow.uri


def log_sweep(uri: str, sweep: Path, rows: list[dict], experiment: str = "pico-sweeps") -> str:
    """The sweep in MLflow as a real one leaves it: a parent run tagged sweep=true, one child run per trial with
    its params, test metrics, tag eval.box_source and results/frames_*.csv; a failed trial's run FAILED with its
    error tag. Returns the parent's id."""
    from mlflow import MlflowClient
    from mlflow.entities import Metric, Param

    client = MlflowClient(uri)
    exp = client.create_experiment(experiment)
    parent = client.create_run(exp, tags={"sweep": "true"}, run_name="ablation").info.run_id
    for row in rows:
        tags = {"mlflow.parentRunId": parent}
        summary = sweep / "trials" / row["trial_id"] / "summary.json"
        tags["eval.box_source"] = json.loads(summary.read_text())["box_source"]
        if row["error"]:
            tags["error"] = row["error"]
        run = client.create_run(exp, tags=tags).info.run_id
        params = [Param(k, str(v)) for k, v in row["params"].items()]
        client.log_batch(run, metrics=[Metric(k, v, 0, 0) for k, v in row["metrics"].items()], params=params)
        for f in sorted((sweep / "trials" / row["trial_id"] / "eval").glob("frames_*.csv")):
            client.log_artifact(run, str(f), artifact_path="results")
        client.set_terminated(run, "FAILED" if row["error"] else "FINISHED")
    client.set_terminated(parent, "FINISHED")
    return parent


def test_the_report_is_rebuilt_from_mlflow_alone(tmp_path, mlflow_uri, mlflow_experiment) -> None:
    three = {"LND": {p: PAPER["LND"][p] for p in ("rt", "rt+seg", "rt+depth")}}  # 6 runs: the server is slow
    recs = make_records(three, n=12, seeds=(0, 1), own_noise=1.0)
    recs[2] = record(recs[2]["preset"], "LND", recs[2]["seed"], {}, "NonFiniteLossError: loss is nan", "ERROR")
    rows = write_sweep(tmp_path / "sweep", recs)
    log_sweep(mlflow_uri, tmp_path / "sweep", rows, mlflow_experiment)
    rebuilt = records_from_mlflow(mlflow_uri, mlflow_experiment)  # the experiment's latest sweep parent
    strip = lambda rs: sorted(({**r, "status": ""} for r in rs), key=lambda r: (r["preset"], r["seed"]))  # noqa: E731
    assert strip(rebuilt) == strip(recs)  # status: Tune's TERMINATED/ERROR vs MLflow's FINISHED/FAILED
    direct = write_report(records_from_trials(rows, tmp_path / "sweep"), tmp_path / "direct", draws=400)
    again = write_report(rebuilt, tmp_path / "mlflow", draws=400)
    for a, b in zip(direct, again, strict=True):
        if a.name not in ("ablation.png", "ablation_records.json"):  # the records differ in status only (above)
            assert a.read_text() == b.read_text(), a.name
    assert "1 failed: NonFiniteLossError: loss is nan" in (tmp_path / "mlflow" / "ablation.md").read_text()
