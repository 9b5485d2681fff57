"""Launched twice by test_multinode (``accelerate launch --config_file configs/accelerate/multi_node.yaml
--num_machines 2 --machine_rank R --main_process_ip 127.0.0.1 ... tests/multinode_step.py BATCH OUT``): one training
step of a BatchNorm-frozen PICO on this rank's half of a fixed batch; every rank saves its world size, rank and
weights to OUT/rank<R>.pt, so that the test can compare the two machines."""

import sys
from pathlib import Path

import torch
from accelerate import Accelerator

from pico_dist.losses import LossConfig
from pico_dist.models import PICO
from pico_dist.train.loop import training_step


def main(batch_path: str, out_dir: str) -> None:
    accelerator = Accelerator(cpu=True)  # as the training loop builds it without a GPU: real gloo ranks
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
    info = {"world_size": accelerator.num_processes, "rank": r, "machine_rank": int(accelerator.state.process_index)}
    torch.save({**info, "state": state}, Path(out_dir) / f"rank{r}.pt")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
