"""A checkpoint's model: whether its weights fit the model its config asks for, said in one line ("trained with
resnet18, its config asks resnet34", the encoder read from the state dict's keys, else the first missing, unexpected
and misshapen keys with their counts, not torch's pages of keys), and the trained model itself (`load_trained_model`).
Used where a checkpoint is loaded: resume, evaluate, export (which imports this module, not the evaluation)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from pico_dist.models import PICO
from pico_dist.train.checkpoint import CheckpointError, load_checkpoint
from pico_dist.train.config import JobConfig, config_from_dict

#: ResNet depth by (bottleneck blocks?, blocks per stage): torchvision's layouts.
RESNET_LAYOUTS: dict[tuple[bool, tuple[int, ...]], str] = {
    (False, (2, 2, 2, 2)): "resnet18",
    (False, (3, 4, 6, 3)): "resnet34",
    (True, (3, 4, 6, 3)): "resnet50",
    (True, (3, 4, 23, 3)): "resnet101",
    (True, (3, 8, 36, 3)): "resnet152",
}


def trained_encoder(state: Mapping[str, Any]) -> str | None:
    """The ResNet a PICO state dict was trained with, read from its keys: bottleneck blocks have a ``conv3``, and
    the depth is the number of blocks per stage (``encoder.layer3.5.*``: six); None when the keys say no ResNet."""
    blocks: dict[int, set[int]] = {}
    bottleneck = False
    for key in state:
        parts = str(key).split(".")
        if len(parts) > 3 and parts[0] == "encoder" and parts[1][:5] == "layer" and parts[1][5:].isdigit():
            if parts[2].isdigit():
                blocks.setdefault(int(parts[1][5:]), set()).add(int(parts[2]))
                bottleneck |= parts[3] == "conv3"
    if sorted(blocks) != [1, 2, 3, 4]:
        return None
    return RESNET_LAYOUTS.get((bottleneck, tuple(len(blocks[i]) for i in (1, 2, 3, 4))))


def trained_rotation(state: Mapping[str, Any]) -> str | None:
    """``9d`` or ``6d``: the rotation head's output size (None when the state dict has none)."""
    head = state.get("pose.rot_head.weight")
    return {9: "9d", 6: "6d"}.get(int(head.shape[0])) if head is not None and head.ndim == 2 else None


def check_model_state(
    path: str | Path, state: Mapping[str, Any], model: torch.nn.Module | None, encoder: str, rotation: str, asks: str
) -> None:
    """CheckpointError in one line unless checkpoint ``path``'s weights ``state`` fit ``model`` (built as ``asks``,
    e.g. "its config", says: ``encoder``, ``rotation``): "trained with resnet18, its config asks resnet34" when the
    encoder (or the rotation head) differs, else a summary of the first missing, unexpected and misshapen keys and
    their counts — not torch's pages of keys. ``model`` None: only the encoder and rotation head are compared (before
    building the model)."""
    path = Path(path)
    trained = trained_encoder(state)
    if trained is not None and trained != encoder:
        raise CheckpointError(f"{path}: trained with {trained}, {asks} asks {encoder} (model.encoder)")
    rot = trained_rotation(state)
    if rot is not None and rot != rotation:
        raise CheckpointError(f"{path}: trained with a {rot} rotation head, {asks} asks {rotation} (model.rotation)")
    if model is None:
        return
    expected = model.state_dict()
    missing = [k for k in expected if k not in state]
    unexpected = [str(k) for k in state if k not in expected]
    misshapen = [
        f"{k} {_shape(state[k])} (model {_shape(v)})"
        for k, v in expected.items()
        if k in state and hasattr(state[k], "shape") and tuple(state[k].shape) != tuple(v.shape)
    ]
    problems = [
        f"{len(keys)} {what} ({', '.join(keys[:3])}{', ...' if len(keys) > 3 else ''})"
        for what, keys in (("missing", missing), ("unexpected", unexpected), ("of another shape", misshapen))
        if keys
    ]
    if problems:
        raise CheckpointError(
            f"{path}: its weights do not fit a {encoder} PICO with a {rotation} rotation head: keys "
            + "; ".join(problems)
        )


def _shape(t: Any) -> str:
    return "x".join(map(str, tuple(t.shape))) or "scalar"


def load_model_state(
    path: str | Path, state: Mapping[str, Any], model: torch.nn.Module, encoder: str, rotation: str, asks: str
) -> None:
    """`check_model_state`, then ``model.load_state_dict(state)``."""
    check_model_state(path, state, model, encoder, rotation, asks)
    model.load_state_dict(state)


def load_trained_model(checkpoint: str | Path) -> tuple[PICO, JobConfig, dict[str, Any]]:
    """Model (eval mode, CPU) and the config it was trained with, from a pico_dist checkpoint."""
    ckpt = load_checkpoint(checkpoint)
    cfg = config_from_dict(ckpt["config"])
    m = cfg.model
    check_model_state(checkpoint, ckpt["model"], None, m.encoder, m.rotation, "its config")  # before building it
    model = PICO(m.encoder, None, m.rotation)
    load_model_state(checkpoint, ckpt["model"], model, m.encoder, m.rotation, "its config")
    return model.eval(), cfg, ckpt
