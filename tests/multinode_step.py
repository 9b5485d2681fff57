"""Launched twice by test_multinode (``accelerate launch --config_file configs/accelerate/multi_node.yaml
--num_machines 2 --machine_rank R --main_process_ip 127.0.0.1 ... tests/multinode_step.py BATCH OUT``): one training
step of a BatchNorm-frozen PICO on this rank's half of a fixed batch (`ddp_one_step.step_on_this_rank`); every rank
saves its world size, rank and weights to OUT/rank<R>.pt, so that the test can compare the two machines."""

import sys
from pathlib import Path

import torch
from ddp_one_step import step_on_this_rank  # this script's folder is on sys.path when launched


def main(batch_path: str, out_dir: str) -> None:
    accelerator, state = step_on_this_rank(batch_path)
    r = accelerator.process_index
    info = {"world_size": accelerator.num_processes, "rank": r, "machine_rank": int(accelerator.state.process_index)}
    torch.save({**info, "state": state}, Path(out_dir) / f"rank{r}.pt")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
