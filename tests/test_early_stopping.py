"""Early stopping after exactly `patience` stale epochs."""

from __future__ import annotations

import math

import pytest

from pico_dist.train.early_stopping import EarlyStopping


def run(values, **kw) -> tuple[EarlyStopping, int]:
    stopper = EarlyStopping(**kw)
    for epoch, v in enumerate(values):
        stopper.step(v, epoch)
        if stopper.should_stop:
            return stopper, epoch
    return stopper, len(values) - 1


def test_stops_after_exactly_patience_stale_epochs() -> None:
    stopper, last = run([5.0, 4.0, 3.0, 3.5, 3.2, 3.0, 9.0, 1.0], patience=3)
    assert last == 5 and stopper.stopped_epoch == 5  # epochs 3, 4, 5 did not beat 3.0
    assert stopper.best == 3.0 and stopper.best_epoch == 2


def test_improvement_resets_the_count() -> None:
    stopper, last = run([5.0, 6.0, 4.0, 6.0, 7.0], patience=2)
    assert last == 4 and stopper.best_epoch == 2


def test_mode_max_min_delta_and_nan() -> None:
    stopper, last = run([0.1, 0.2, 0.205, 0.3], patience=1, mode="max", min_delta=0.01)
    assert last == 2 and stopper.best == 0.2
    stopper, _ = run([math.nan, 1.0], patience=5)
    assert stopper.best == 1.0 and stopper.best_epoch == 1


def test_state_round_trip_and_validation() -> None:
    a, _ = run([3.0, 2.0, 2.5], patience=4)
    b = EarlyStopping(patience=4)
    b.load_state_dict(a.state_dict())
    assert b == a
    with pytest.raises(ValueError):
        EarlyStopping(patience=0)
    with pytest.raises(ValueError):
        EarlyStopping(mode="median")
