"""What a training run checks before it loads torch's stack, so that bad input fails in a fraction of a second, in
one line, and before anything is written: a new run into a folder holding a previous one, an unsupported or
unreachable tracking store, a missing data folder or evaluation split, a resume checkpoint that does not exist.

``train.py`` (`pico_dist.train.cli`) runs `preflight` on every rank before it imports the loop and hands what it
found to `pico_dist.train.loop.train`, which runs it itself when called without (a sweep trial, a caller of the
library). What needs torch to check (a detector,
the resume checkpoint's encoder, the encoder weights) fails in the loop's set-up, still before the first epoch.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

from pico_dist.data.surgripe import require_splits
from pico_dist.tracking.uri import check_tracking_uri, resolve_tracking_uri, tracking_uri_source
from pico_dist.train.config import JobConfig


@dataclass(frozen=True)
class Preflight:
    """What `preflight` found: the previous run's outputs a new run replaces (`refuse_previous_run`), the
    tracking URI the run logs to (None: tracking off), the checkpoint it resumes from (None: it starts fresh)."""

    previous_outputs: list[Path]
    tracking_uri: str | None
    resume: Path | None


def preflight(cfg: JobConfig, overwrite: bool = False) -> Preflight:
    """Every check of the module docstring, in the order a user meets them; raises the first problem's error."""
    previous = refuse_previous_run(cfg, overwrite)
    uri = resolve_tracking_uri(cfg.tracking.tracking_uri) if cfg.tracking.enabled else None
    if uri is not None:  # unreachable: fail before any work
        check_tracking_uri(uri, source=tracking_uri_source(cfg.tracking.tracking_uri, "tracking.tracking_uri"))
    check_eval_splits(cfg)  # a missing test split fails now, not after the epochs
    return Preflight(previous, uri, resume_path(cfg))


#: What marks a folder as holding a training run: train.output.resume=none refuses to start another there.
PREVIOUS_RUN_MARKERS = ("config.yaml", "checkpoints")
#: What a run writes into train.output.dir (``--overwrite`` removes these, and only these, before a new run).
RUN_OUTPUTS = ("checkpoints", "eval", "config.yaml", "history.json", "summary.json", "training_curves.png")


def refuse_previous_run(cfg: JobConfig, overwrite: bool = False) -> list[Path]:
    """The previous run's outputs in ``train.output.dir`` that a new run (``train.output.resume=none``) replaces; a
    FileExistsError naming the folder when it holds a previous run (its ``config.yaml`` or ``checkpoints/``) and
    ``overwrite`` is not set. ``train.output.resume=auto`` (a sweep trial, a restarted job) and a resume path write
    into it as before; other files there (a detector, an export) are left alone."""
    out = Path(cfg.train.output.dir)
    if cfg.train.output.resume != "none" or not out.is_dir():
        return []
    found = [name for name in PREVIOUS_RUN_MARKERS if (out / name).exists()]
    if found and not overwrite:
        shown = ", ".join(f"{n}/" if (out / n).is_dir() else n for n in found)
        raise FileExistsError(
            f"{out}: holds a previous training run ({shown}); train.output.resume=auto continues it, another "
            "train.output.dir starts a new one, --overwrite replaces it"
        )
    return [out / name for name in RUN_OUTPUTS if (out / name).exists()] if found else []


def clear_previous_run(outputs: list[Path]) -> None:
    """Remove what `refuse_previous_run` returned (main process, ``--overwrite``)."""
    for path in outputs:
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink(missing_ok=True)


def check_eval_splits(cfg: JobConfig) -> None:
    """With ``eval.at_end``: every split of ``eval.splits`` must be a readable split of ``data.root`` before
    training starts (a DataError naming the missing folder and the splits there), not an empty evaluation after it.
    The TRAIN split is read first, so that a missing data folder reads as it always did."""
    if not cfg.eval.at_end:
        return
    d, named_by = cfg.data, f"eval.splits=[{', '.join(cfg.eval.splits)}]"
    require_splits(d.root, d.tool, list(cfg.eval.splits), d.train_split, named_by=named_by)


def resume_path(cfg: JobConfig) -> Path | None:
    r = cfg.train.output.resume
    if r == "none":
        return None
    path = Path(cfg.train.output.dir) / "checkpoints" / "last.pt" if r == "auto" else Path(r)
    if r == "auto" and not path.is_file():
        return None  # nothing to resume yet: start fresh
    if not path.is_file():
        raise FileNotFoundError(f"train.output.resume={r}: checkpoint {path} does not exist")
    return path
