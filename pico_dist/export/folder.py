"""The export's folder: which one it may write (no torch here, so that `pico-dist export` refuses a folder before
it loads torch's stack)."""

from __future__ import annotations

from pathlib import Path

from pico_dist.io import refuse_non_empty

__all__ = ["EXPORT", "refuse_out"]

#: What the export is called in `refuse_non_empty`'s message.
EXPORT = "pico-dist export"


def refuse_out(model_dir: str | Path, overwrite: bool, inputs: dict[str, str | Path | None] | None = None) -> Path:
    """`refuse_non_empty` for the export's folder, and never a folder holding one of ``inputs`` (name -> path: the
    checkpoint, the detector, the data), which ``overwrite`` would delete with it. Returns the folder."""
    model_dir = refuse_non_empty(model_dir, EXPORT, overwrite)
    here = model_dir.resolve()
    for what, path in (inputs or {}).items():
        if path is not None and Path(path).resolve().is_relative_to(here) and model_dir.is_dir():
            raise FileExistsError(
                f"{model_dir}: holds the {what} ({path}), which the export would replace with the folder; "
                "export to another --out"
            )
    return model_dir
