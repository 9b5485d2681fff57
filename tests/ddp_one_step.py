"""Launched by test_train (``accelerate launch [--multi_gpu --num_processes 2] tests/ddp_one_step.py BATCH OUT``):
one training step of a BatchNorm-frozen PICO on this rank's share of a fixed batch of 8; rank 0 saves the weights.
`step_on_this_rank` is also what tests/multinode_step.py runs on each of two "machines".

A launched script rather than ``accelerate.debug_launcher``: that forks the pytest process, and a fork of a
process whose OpenMP pool already ran can deadlock.
"""

import sys

import torch
from accelerate import Accelerator

from pico_dist.losses import LossConfig
from pico_dist.models import PICO
from pico_dist.train.loop import training_step


def step_on_this_rank(batch_path: str) -> tuple[Accelerator, dict[str, torch.Tensor]]:
    """One `training_step` on this rank's equal share of the batch saved at ``batch_path``; the accelerator (built
    as the training loop builds it without a GPU: real gloo ranks) and the weights after the step."""
    accelerator = Accelerator(cpu=True)
    batch = torch.load(batch_path, weights_only=False)
    n = next(iter(batch.values())).shape[0] // accelerator.num_processes
    r = accelerator.process_index
    local = {k: v[r * n : (r + 1) * n] for k, v in batch.items()}
    torch.manual_seed(0)
    model = PICO("resnet18").eval()  # BatchNorm statistics are per rank without SyncBatchNorm: freeze them
    opt = torch.optim.SGD(model.parameters(), lr=0.5)
    model, opt = accelerator.prepare(model, opt)
    training_step(model, local, opt, LossConfig(preset="full"), accelerator)
    state = {k: v.detach().clone() for k, v in accelerator.unwrap_model(model).state_dict().items()}
    return accelerator, state


def main(batch_path: str, out_path: str) -> None:
    accelerator, state = step_on_this_rank(batch_path)
    if accelerator.is_main_process:
        torch.save({"world_size": accelerator.num_processes, **state}, out_path)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
