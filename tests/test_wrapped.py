"""The model inside Accelerate's wrappers (pico_dist.train.wrapped): DDP and torch.compile come off, the state dict
has the bare model's keys, and none of it imports DeepSpeed outside a DeepSpeed run."""

from __future__ import annotations

import subprocess
import sys

import pytest
import torch
import torch.distributed as dist
from accelerate import Accelerator
from helpers import ROOT, free_port
from torch.nn.parallel import DistributedDataParallel

from pico_dist.train.wrapped import bare_model, model_state_dict


@pytest.fixture(scope="module")
def accelerator() -> Accelerator:
    return Accelerator(cpu=True)


@pytest.fixture
def one_rank_group():
    """A gloo process group of one rank on 127.0.0.1 (DDP needs one), destroyed after the test."""
    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{free_port()}", rank=0, world_size=1)
    yield
    dist.destroy_process_group()


def test_a_bare_model_is_returned_as_it_is(accelerator) -> None:
    model = torch.nn.Linear(3, 2)
    assert bare_model(accelerator, model) is model
    assert model_state_dict(accelerator, model).keys() == model.state_dict().keys()


def test_ddp_and_compile_come_off_in_the_order_accelerate_puts_them_on(accelerator, one_rank_group) -> None:
    model = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.ReLU(), torch.nn.Linear(4, 2))
    wrapped = torch.compile(DistributedDataParallel(model))  # Accelerate: DDP first, then compile around it
    assert next(iter(wrapped.state_dict())).startswith("_orig_mod.module.")  # what a checkpoint must not hold
    assert bare_model(accelerator, wrapped) is model
    assert bare_model(accelerator, DistributedDataParallel(model)) is model
    state = model_state_dict(accelerator, wrapped)
    assert list(state) == list(model.state_dict())
    assert all(torch.equal(state[k], v) for k, v in model.state_dict().items())


def test_unwrapping_does_not_import_deepspeed() -> None:
    """Accelerate's own unwrap_model imports DeepSpeed when installed; a DDP or one-process run must not pay it."""
    pytest.importorskip("deepspeed", reason="the property is about an installed DeepSpeed")
    code = (
        "import sys, torch; from accelerate import Accelerator;"
        "from pico_dist.train.wrapped import bare_model, model_state_dict;"
        "acc = Accelerator(cpu=True); m = acc.prepare(torch.nn.Linear(2, 2));"
        "bare_model(acc, m); model_state_dict(acc, m); print('deepspeed' in sys.modules)"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip() == "False"
