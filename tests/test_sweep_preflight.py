"""A sweep checks every trial's config and data before Ray and MLflow start, and its exit code says whether its trials
finished: the grid expansion, the errors that name the trial and the folder, and the last line's counts."""

from __future__ import annotations

from pathlib import Path

import pytest
from helpers import ROOT

from pico_dist.data.surgripe import DataError
from pico_dist.sweep.driver import SweepResult, TrialRow
from pico_dist.sweep.preflight import check_trial_data, trial_configs, trial_points
from pico_dist.sweep.space import ablation_space, loss_weight_space
from pico_dist.train.config import ConfigError

SMOKE = str(ROOT / "configs" / "smoke.yaml")


def test_a_grid_expands_to_every_combination() -> None:
    points = trial_points(ablation_space(["rt", "full"], ["LND", "MBF"], [0, 1, 2]))
    assert len(points) == 12
    assert {"loss.preset": "full", "data.tool": "MBF", "train.seed": 2} in points


def test_a_search_space_is_checked_at_its_bounds() -> None:
    points = trial_points(loss_weight_space(0.1, 10.0, terms=("rotation", "seg")))
    weights = {(p["loss.weights.rotation"], p["loss.weights.seg"]) for p in points}
    assert weights == {(0.1, 0.1), (10.0, 10.0)}  # each bound once, not their product
    assert all(p["loss.preset"] == "full" for p in points)


def test_a_value_only_tune_can_draw_is_left_to_the_trial() -> None:
    from ray import tune

    space = {"loss.preset": tune.grid_search(["rt", "full"]), "train.optimizer.lr": tune.sample_from(lambda spec: 1e-3)}
    assert trial_points(space) == [{"loss.preset": "rt"}, {"loss.preset": "full"}]
    assert [c.loss.preset for c in trial_configs(SMOKE, [], None, space)] == ["rt", "full"]


def test_every_trial_config_loads_as_the_trial_loads_it(synth_root) -> None:
    configs = trial_configs(SMOKE, ["train.epochs=2"], str(synth_root), ablation_space(["rt", "full"], ["LND"], [0, 1]))
    assert [(c.loss.preset, c.train.seed) for c in configs] == [("rt", 0), ("rt", 1), ("full", 0), ("full", 1)]
    assert all(c.train.epochs == 2 and Path(c.data.root) == synth_root for c in configs)


def test_a_bad_sweep_override_fails_once_without_a_trial_name() -> None:
    with pytest.raises(ConfigError, match="train.foo") as e:
        trial_configs(SMOKE, ["train.foo=1"], None, ablation_space(["rt"], ["LND"], [0]))
    assert "trial " not in str(e.value)


def test_a_bad_trial_point_names_the_trial() -> None:
    space = {"loss.preset": "full", "train.epochs": {"grid_search": [2, "many"]}}
    with pytest.raises(ConfigError, match=r"trial .*train.epochs=many.*train.epochs"):
        trial_configs(SMOKE, [], None, space)


def test_a_missing_tool_or_eval_split_is_named_before_any_trial(synth_root) -> None:
    tools = trial_configs(SMOKE, [], str(synth_root), ablation_space(["rt"], ["LND", "XYZ"], [0]))
    with pytest.raises(DataError, match=rf"{synth_root}/XYZ/TRAIN: split folder does not exist"):
        check_trial_data(tools)
    splits = trial_configs(SMOKE, ["eval.splits=[TSET]"], str(synth_root), ablation_space(["rt"], ["LND"], [0]))
    with pytest.raises(DataError, match=r"LND/TSET: split folder does not exist \(found: TEST, TEST_OCC, TRAIN\)"):
        check_trial_data(splits)
    check_trial_data(trial_configs(SMOKE, [], str(synth_root), ablation_space(["rt"], ["LND"], [0])))


def _result(errors: list[str | None], tmp_path: Path) -> SweepResult:
    rows = [TrialRow(f"t{i}", {}, "ERROR" if e else "TERMINATED", e, {}, str(tmp_path)) for i, e in enumerate(errors)]
    return SweepResult(tmp_path, "parent", None, rows, 1.0)


def test_the_last_line_counts_failed_trials_and_the_exit_code_follows(tmp_path) -> None:
    from pico_dist.sweep.cli import outcome

    line, code = outcome("grid", _result(["KeyError: foo"] * 6, tmp_path), interrupted=False)
    assert code == 1 and "all 6 trials failed (first: KeyError: foo)" in line
    line, code = outcome("grid", _result([None, "ValueError: x", None], tmp_path), interrupted=False)
    assert code == 1 and "1 of 3 trials failed" in line and str(tmp_path / "trials.json") in line
    line, code = outcome("grid", _result([None, None], tmp_path), interrupted=True)
    assert code == 1 and "--resume --name grid" in line
    assert outcome("grid", _result([None, None], tmp_path), interrupted=False) == (
        "sweep grid: all 2 trials finished",
        0,
    )


class _Grid(list):
    """A ResultGrid's shape: its results, and Tune's trials behind them (with their status)."""

    def __init__(self, results, statuses):
        super().__init__(results)
        self._experiment_analysis = type("A", (), {"trials": [type("T", (), {"status": s})() for s in statuses]})()


def test_a_trial_the_stop_caught_half_way_is_unfinished_not_stopped(tmp_path) -> None:
    """A search's early stops (ASHA: Tune's TERMINATED without done_epochs) are STOPPED; trials still pending or
    running when the sweep was interrupted are UNFINISHED, so the sweep says to resume instead of "finished"."""
    from types import SimpleNamespace

    from pico_dist.sweep.driver import rows_of

    def result(metrics):
        return SimpleNamespace(metrics=metrics, config={}, error=None, path=str(tmp_path / "t"))

    grid = _Grid(
        [result({"done_epochs": 16}), result({"training_iteration": 4}), result({"training_iteration": 9}), result({})],
        ["TERMINATED", "TERMINATED", "RUNNING", "PENDING"],
    )
    assert [r.status for r in rows_of(grid)] == ["TERMINATED", "STOPPED", "UNFINISHED", "UNFINISHED"]
