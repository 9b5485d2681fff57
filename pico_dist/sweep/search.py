"""The loss-weight search: Optuna's TPE through Ray Tune, an ASHA scheduler (or none), and the best weights
written as a config that ``train.py`` takes."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pico_dist.sweep.driver import SweepOptions, SweepResult
from pico_dist.train.config import load_config, save_config

OBJECTIVE_KEY = "objective"


def search_config(
    opts: SweepOptions, trials: int, scheduler: str = "asha", grace_epochs: int | None = None, seed: int = 0
) -> dict[str, Any]:
    """`TuneConfig` arguments: minimise ``objective`` with TPE over ``trials`` samples; with ``scheduler="asha"`` an
    ASHA scheduler over epochs (one report per epoch, plus the final one) stops the worse trials after
    ``grace_epochs`` (default: a quarter of the epochs, at least 1)."""
    from ray.tune.schedulers import ASHAScheduler
    from ray.tune.search.optuna import OptunaSearch

    if trials < 1:
        raise ValueError(f"--trials must be >= 1, got {trials}")
    epochs = load_config(opts.config, [*opts.overrides, *([f"data.root={opts.data_root}"] if opts.data_root else [])])
    max_t = epochs.train.epochs + 1
    kw: dict[str, Any] = {
        "metric": OBJECTIVE_KEY,
        "mode": "min",
        "search_alg": OptunaSearch(seed=seed),
        "num_samples": trials,
    }
    if scheduler == "asha":
        grace = grace_epochs or max(1, epochs.train.epochs // 4)
        kw["scheduler"] = ASHAScheduler(time_attr="training_iteration", max_t=max_t, grace_period=grace)
    elif scheduler != "none":
        raise ValueError(f"scheduler must be asha or none, got {scheduler!r}")
    return kw


def best_params(result: SweepResult) -> dict[str, Any]:
    """The params of the trial with the lowest ``objective`` over all its reports."""
    best = result.results.get_best_result(metric=OBJECTIVE_KEY, mode="min", scope="all")
    return dict(best.config)


def best_weights_config(result: SweepResult, opts: SweepOptions) -> tuple[Path, dict[str, float]]:
    """Write the base config with the best trial's weights as ``<sweep>/best_loss_weights.yaml`` (usable as
    ``train.py --config``), log it to the parent run; returns (path, weights)."""
    params = best_params(result)
    overrides = [*opts.overrides, *[f"{k}={v}" for k, v in params.items()]]
    cfg = load_config(opts.config, overrides)
    path = save_config(cfg, result.sweep_dir / "best_loss_weights.yaml")
    weights = {k.removeprefix("loss.weights."): float(v) for k, v in params.items() if k.startswith("loss.weights.")}
    if result.tracking_uri and result.parent_run_id:
        from mlflow import MlflowClient

        client = MlflowClient(result.tracking_uri)
        client.log_artifact(result.parent_run_id, str(path))
        for term, w in weights.items():
            client.log_metric(result.parent_run_id, f"best_weight/{term}", w)
    return path, weights
