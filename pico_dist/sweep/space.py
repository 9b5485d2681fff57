"""Search spaces as dotted config keys: ``{"loss.preset": ..., "data.tool": ..., "train.seed": ...}`` is what a
trial receives, and each key becomes a ``key=value`` override of the sweep's base config; a space in words
(`describe_space`: ``preset=rt,full × tool=LND × seed=0,1``) names the sweep's parent run."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from pico_dist.losses.config import PRESETS

#: The paper's Table 2 rows and our differentiable-projection variant, in the paper's order.
ABLATION_PRESETS: tuple[str, ...] = ("rt", "rt+seg", "rt+depth", "rt+seg+depth", "full", "full-soft")

#: The seven terms of the paper's loss, whose weights `loss_weight_space` searches (preset ``full``).
LOSS_TERMS: tuple[str, ...] = ("rotation", "translation_xy", "translation_z", "seg", "depth", "points", "projection")


def ablation_space(presets: Sequence[str], tools: Sequence[str], seeds: Sequence[int]) -> dict[str, Any]:
    """Tune param space of the ablation grid: presets × tools × seeds (a grid search on each key)."""
    from ray import tune

    unknown = sorted(set(presets) - set(PRESETS))
    if unknown:
        raise ValueError(f"unknown preset(s) {unknown}; choose from {sorted(PRESETS)}")
    if not presets or not tools or not seeds:
        raise ValueError("the grid needs at least one preset, one tool and one seed")
    return {
        "loss.preset": tune.grid_search(list(presets)),
        "data.tool": tune.grid_search(list(tools)),
        "train.seed": tune.grid_search([int(s) for s in seeds]),
    }


def loss_weight_space(low: float = 0.1, high: float = 10.0, terms: Sequence[str] = LOSS_TERMS) -> dict[str, Any]:
    """Tune param space of the loss-weight search: ``loss.weights.<term>`` log-uniform in [low, high] for each
    term, on preset ``full``."""
    from ray import tune

    if not 0 < low < high:
        raise ValueError(f"weight bounds must satisfy 0 < low < high, got low={low}, high={high}")
    unknown = sorted(set(terms) - set(PRESETS["full"]))
    if unknown:
        raise ValueError(f"term(s) {unknown} are not in preset full; choose from {sorted(PRESETS['full'])}")
    return {"loss.preset": "full", **{f"loss.weights.{t}": tune.loguniform(low, high) for t in terms}}


def overrides_of(params: Mapping[str, Any]) -> list[str]:
    """A trial's params ``{"loss.preset": "rt", "train.seed": 0}`` -> ``["loss.preset=rt", "train.seed=0"]``."""
    return [f"{k}={v}" for k, v in params.items()]


def trial_label(params: Mapping[str, Any]) -> str:
    """A short readable name of a trial: ``rt-LND-s0``, or the weights ``w:rotation=1.2,seg=0.3``."""
    if "loss.preset" in params and "data.tool" in params and "train.seed" in params:
        return f"{params['loss.preset']}-{params['data.tool']}-s{params['train.seed']}"
    weights = {k.removeprefix("loss.weights."): v for k, v in params.items() if k.startswith("loss.weights.")}
    if weights:
        return "w:" + ",".join(f"{k}={float(v):.3g}" for k, v in sorted(weights.items()))
    return ",".join(f"{k}={v}" for k, v in params.items()) or "trial"


def _short(key: str) -> str:
    """The last part of a dotted key: ``loss.preset`` -> ``preset``."""
    return key.rsplit(".", 1)[-1]


def _number(x: Any) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def _is_grid(value: Any) -> bool:
    return isinstance(value, Mapping) and "grid_search" in value


def _is_sampled(value: Any) -> bool:
    """A Tune domain (``tune.choice``, ``tune.uniform``, ``tune.loguniform``, ``tune.randint``...), by duck type."""
    if isinstance(value, str | int | float | bool | Mapping) or value is None:
        return False
    return hasattr(value, "categories") or (hasattr(value, "lower") and hasattr(value, "upper"))


def describe_domain(value: Any) -> str:
    """One search-space entry in words: a Tune ``grid_search`` dict -> ``rt,full``; a sampled domain ->
    ``loguniform(0.1, 10)``, ``uniform(0, 1)``, ``choice(a,b)``; a constant as is."""
    if _is_grid(value):
        return ",".join(_number(v) for v in value["grid_search"])
    if _is_sampled(value) and hasattr(value, "categories"):
        return "choice(" + ",".join(_number(v) for v in value.categories) + ")"
    if _is_sampled(value):
        sampler = getattr(value, "sampler", None)
        sampler = type(getattr(sampler, "sampler", sampler)).__name__.lower()  # a quantized sampler wraps one
        kind = "loguniform" if "log" in sampler else "randint" if type(value).__name__ == "Integer" else "uniform"
        return f"{kind}({_number(value.lower)}, {_number(value.upper)})"
    return _number(value)


def describe_space(space: Mapping[str, Any]) -> str:
    """A search space in one line: ``preset=rt,full × tool=LND × seed=0,1``; keys sampled from the same domain are
    grouped, ``preset=full × 7 loss.weights.* ~ loguniform(0.1, 10)``."""
    parts: list[str] = []
    sampled: dict[str, list[str]] = {}
    for key, value in space.items():
        text = describe_domain(value)
        if _is_sampled(value):
            sampled.setdefault(text, []).append(key)
        else:
            parts.append(f"{_short(key)}={text}")
    for text, keys in sampled.items():
        prefix = keys[0].rsplit(".", 1)[0] if "." in keys[0] else ""
        if len(keys) > 1 and prefix and all(k.startswith(prefix + ".") for k in keys):
            parts.append(f"{len(keys)} {prefix}.* ~ {text}")
        else:
            parts.append(f"{','.join(_short(k) for k in keys)} ~ {text}")
    return " × ".join(parts)


#: Named objectives of the loss-weight search (all minimised): weighted sums of logged validation values.
OBJECTIVES: dict[str, dict[str, float]] = {
    "rot": {"val/rot_error_deg": 1.0},
    "rot_sym": {"val/rot_error_sym_deg": 1.0},
    "trans": {"val/trans_error_mm": 1.0},
    "rot+trans": {"val/rot_error_deg": 1.0, "val/trans_error_mm": 1.0},
    "add": {"val/add_mean_mm": 1.0},
    "loss": {"val/loss": 1.0},
}


def parse_objective(text: str) -> dict[str, float]:
    """A named objective (`OBJECTIVES`) or a weighted sum of logged keys: ``val/rot_error_deg+0.5*val/trans_error_mm``
    -> ``{"val/rot_error_deg": 1.0, "val/trans_error_mm": 0.5}`` (minimised)."""
    if text in OBJECTIVES:
        return dict(OBJECTIVES[text])
    terms: dict[str, float] = {}
    for part in text.replace(" ", "").split("+"):
        weight, _, key = part.rpartition("*")
        if not key.startswith(("val/", "train/")):
            raise ValueError(
                f"objective {text!r}: {key!r} is not a logged val/ or train/ value; use one of {sorted(OBJECTIVES)} "
                "or a sum like val/rot_error_deg+0.5*val/trans_error_mm"
            )
        try:
            terms[key] = terms.get(key, 0.0) + (float(weight) if weight else 1.0)
        except ValueError as e:
            raise ValueError(f"objective {text!r}: {weight!r} is not a number") from e
    return terms


def objective_value(objective: dict[str, float], logs: dict[str, float]) -> float:
    """The objective's value for one epoch's ``logs`` (a missing key is an error naming it)."""
    missing = [k for k in objective if k not in logs]
    if missing:
        raise KeyError(f"objective needs {missing}, which the run does not log; logged: {sorted(logs)[:20]} ...")
    return float(sum(w * logs[k] for k, w in objective.items()))
