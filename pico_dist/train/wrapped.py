"""The model inside Accelerate's wrappers (DDP, ``torch.compile``, a DeepSpeed engine), and its state dict, for the
checkpoint, the resume and the validation images.

Accelerate's own ``unwrap_model``/``get_state_dict`` import DeepSpeed whenever it is installed (to test for its
engine), which costs every training process DeepSpeed's import even when it trains with DDP or on one process. Only
a DeepSpeed run goes through them here.
"""

from __future__ import annotations

from typing import Any, cast

import torch
from accelerate import Accelerator
from accelerate.utils import DistributedType, is_compiled_module
from torch.nn.parallel import DataParallel, DistributedDataParallel


def bare_model(acc: Accelerator, model: torch.nn.Module) -> torch.nn.Module:
    """``model`` without the wrappers ``acc.prepare`` put around it: under DeepSpeed, Accelerate's ``unwrap_model``;
    else the module inside ``torch.compile`` and DDP (or DataParallel), in the order Accelerate wraps them."""
    if acc.distributed_type == DistributedType.DEEPSPEED:
        return acc.unwrap_model(model)
    if is_compiled_module(model):  # torch.compile's OptimizedModule, the outermost wrapper
        model = cast(torch.nn.Module, model._orig_mod)
    while isinstance(model, DistributedDataParallel | DataParallel):
        model = model.module
    return model


def model_state_dict(acc: Accelerator, model: torch.nn.Module) -> dict[str, Any]:
    """The full state dict of the prepared ``model``. Under DeepSpeed a collective (every rank calls it, as
    Accelerate's ``get_state_dict`` gathers what ZeRO shards); else the bare model's ``state_dict()``."""
    if acc.distributed_type == DistributedType.DEEPSPEED:
        return acc.get_state_dict(model)
    return bare_model(acc, model).state_dict()
