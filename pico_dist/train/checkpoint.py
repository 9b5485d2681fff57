"""Checkpoints: ``last`` every epoch, ``best`` on improvement; loaded with ``torch.load(weights_only=True)``.

A checkpoint holds the model, optimiser and scheduler states, the epoch, the RNG states (python, numpy,
torch, CUDA), the resolved config, the monitored metric, the early-stopping state and the epoch history.
Writes are atomic (temporary file, then rename), so a run killed mid-write never leaves a torn file. torch is
imported where it is used: `checkpoint_file` checks a path without it, before a command loads torch's stack.
"""

from __future__ import annotations

import random
from pathlib import Path
from typing import Any

import numpy as np

from pico_dist.io import atomic_write


def rng_state() -> dict[str, Any]:
    """RNG states as plain types and tensors (loadable with weights_only=True)."""
    import torch

    legacy = np.random.get_state(legacy=True)  # noqa: NPY002 - the global state is what we save
    if not isinstance(legacy, tuple):  # the global RandomState is always MT19937, whose legacy state is a tuple
        raise TypeError(f"numpy's global RNG state is not MT19937's tuple: {type(legacy).__name__}")
    kind, keys, pos, has_gauss, cached = legacy
    state: dict[str, Any] = {
        "python": random.getstate(),
        "numpy": {
            "kind": kind,
            "keys": torch.from_numpy(keys.astype(np.int64)),
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "cached": float(cached),
        },
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    import torch

    random.setstate(_as_tuple(state["python"]))
    n = state["numpy"]
    np.random.set_state((n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached"]))  # noqa: NPY002
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def _as_tuple(x: Any) -> Any:
    return tuple(_as_tuple(v) for v in x) if isinstance(x, list | tuple) else x


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> Path:
    """Atomically write payload to path (`pico_dist.io.atomic_write`)."""
    import torch

    return atomic_write(path, lambda f: torch.save(payload, f))


class CheckpointError(ValueError):
    """A file is not a pico_dist checkpoint; the message names the file and says why."""


def checkpoint_file(path: str | Path) -> Path:
    """``path`` as a Path when it is a file (what it holds is `load_checkpoint`'s to check); a CheckpointError for a
    folder, FileNotFoundError when there is nothing there. Needs no torch."""
    path = Path(path)
    if path.is_dir():
        raise CheckpointError(f"{path}: is a folder, not a checkpoint file (e.g. runs/<run>/checkpoints/best.pt)")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: checkpoint does not exist")
    return path


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Load a checkpoint on the CPU with weights_only=True; a clear error if it is missing or not one of ours."""
    import torch

    path = checkpoint_file(path)
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - a foreign file fails in many ways (UnpicklingError, RuntimeError, ...)
        raise CheckpointError(
            f"{path}: not a pico_dist checkpoint (torch.load(weights_only=True) failed: {_load_error_summary(e)})"
        ) from e
    if not isinstance(ckpt, dict) or "model" not in ckpt or "config" not in ckpt:
        got = f"a dict with keys {sorted(map(str, ckpt))[:6]}" if isinstance(ckpt, dict) else type(ckpt).__name__
        raise CheckpointError(
            f"{path}: not a pico_dist checkpoint (expected a dict with keys 'model' and 'config', got {got})"
        )
    return ckpt


def _load_error_summary(e: Exception) -> str:
    """The gist of a torch.load error in one line: its type and first sentence (the weights-only unpickler's
    own reason rather than its multi-paragraph preamble)."""
    text = str(e)
    if "WeightsUnpickler error:" in text:
        text = text.split("WeightsUnpickler error:", 1)[1]
    lines = text.strip().splitlines()
    first = lines[0].split(". ")[0].strip() if lines else ""
    return f"{type(e).__name__}: {first}" if first else f"{type(e).__name__} (empty or truncated file?)"
