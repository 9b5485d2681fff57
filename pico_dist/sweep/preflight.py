"""What a sweep checks before Ray and MLflow start, so that bad input costs seconds, not a cluster's start-up and a
failed trial per grid point: every trial's config (the base file, the sweep's overrides and the trial's params) and
the data each trial reads (its tool's TRAIN split and the evaluation splits). A search space's ranges are checked at
their bounds; a grid's every value is checked."""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pico_dist.data.surgripe import SurgRIPESplit, require_splits
from pico_dist.sweep.space import overrides_of, trial_label
from pico_dist.train.config import ConfigError, JobConfig, load_config


def _values(value: Any) -> list[Any] | None:
    """The values of one search-space entry worth checking: a grid's every value, a range's two bounds, a choice's
    every category, or the constant itself; None for a value only Tune can draw (``tune.sample_from``, which may
    read the trial's other params)."""
    from ray.tune.search.sample import Categorical, Domain, Float, Integer

    if isinstance(value, Mapping) and set(value) == {"grid_search"}:
        return list(value["grid_search"])
    if isinstance(value, Categorical):  # tune.choice
        return list(value.categories)
    if isinstance(value, Float):  # tune.uniform / loguniform / quniform ...
        return [value.lower, value.upper]
    if isinstance(value, Integer):  # tune.randint: upper is exclusive
        return [value.lower, value.upper - 1]
    if isinstance(value, Domain):  # tune.sample_from and other custom samplers
        return None
    return [value]


def trial_points(param_space: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The points of ``param_space`` worth checking: every combination of the grids' values (what Tune runs), each
    with every sampled key at its first value, its second ... (bounds of a range, a choice's categories), so that each
    value appears once without the product of all of them. ``{"loss.preset": grid_search(["rt", "full"]),
    "train.optimizer.lr": loguniform(1e-4, 1e-2)}`` -> rt and full, each at lr 1e-4 and at 1e-2."""
    grids = {
        k: v["grid_search"] for k, v in param_space.items() if isinstance(v, Mapping) and set(v) == {"grid_search"}
    }
    drawn = {k: _values(v) for k, v in param_space.items() if k not in grids}
    sampled = {k: v for k, v in drawn.items() if v is not None}  # a sample_from key keeps the base config's value
    variants = max((len(v) for v in sampled.values()), default=1)
    points = []
    for combo in itertools.product(*grids.values()):
        for i in range(variants):
            point = {**dict(zip(grids, combo, strict=True)), **{k: v[min(i, len(v) - 1)] for k, v in sampled.items()}}
            points.append({k: point[k] for k in param_space if k in point})
    return points


def trial_configs(
    config: str, overrides: list[str], data_root: str | None, param_space: Mapping[str, Any]
) -> list[JobConfig]:
    """The config of each `trial_points` point, loaded as a trial loads it. A bad base config or sweep override is the
    `ConfigError` of `load_config`; a bad point also names the trial (``trial rt-LND-s0: …``)."""
    data = [f"data.root={data_root}"] if data_root else []
    load_config(config, [*overrides, *data])
    configs = []
    for point in trial_points(param_space):
        try:
            configs.append(load_config(config, [*overrides, *data, *overrides_of(point)]))
        except ConfigError as e:
            raise ConfigError(f"trial {trial_label(point)}: {e}") from e
    return configs


def check_trial_data(configs: list[JobConfig]) -> None:
    """Each trial's data exists: its tool's TRAIN split and, when it evaluates at the end, every ``eval.splits``
    split (`pico_dist.data.surgripe.require_splits`: a `DataError` naming the missing folder and what is there),
    once for each distinct (root, tool, TRAIN split, evaluation splits) of the trials."""
    needed = dict.fromkeys(  # in the trials' order
        (
            str(Path(c.data.root).resolve()),
            c.data.tool,
            c.data.train_split,
            tuple(c.eval.splits if c.eval.at_end else ()),
        )
        for c in configs
    )
    for root, tool, train_split, splits in needed:
        if splits:
            require_splits(root, tool, list(splits), train_split)
        else:
            SurgRIPESplit(root, tool, train_split)
