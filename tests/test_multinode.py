"""The multi-node launch of k8s/ (an Indexed Job: machine rank = completion index, rank 0 the main process) run as two
"machines" on localhost: `accelerate launch --config_file configs/accelerate/multi_node.yaml --num_machines 2
--machine_rank 0|1 --main_process_ip 127.0.0.1`, one CPU process each. Both see world size 2 and hold the same
weights after a step, which differ from the initial ones."""

from __future__ import annotations

import os
import subprocess

import pytest
import torch
from helpers import ROOT, accelerate_with_config, free_port
from torch.utils.data import DataLoader

from pico_dist.data.config import DataConfig
from pico_dist.data.dataset import PICODataset
from pico_dist.data.surgripe import SurgRIPESplit
from pico_dist.models import PICO


def machine(rank: int, port: int, batch, out) -> list[str]:
    """The Job's launch line (k8s/base/train-multinode.yaml) for one machine, on localhost, CPU processes."""
    return [
        *accelerate_with_config("multi_node.yaml"),
        "--num_machines",
        "2",
        "--machine_rank",
        str(rank),
        "--main_process_ip",
        "127.0.0.1",
        "--main_process_port",
        str(port),
        "--num_processes",
        "2",  # one per machine
        "--mixed_precision",
        "no",
        "--dynamo_backend",
        "no",
        str(ROOT / "tests" / "multinode_step.py"),
        str(batch),
        str(out),
    ]


@pytest.mark.slow
def test_two_machines_on_localhost_train_one_step_to_the_same_weights(synth_root, tmp_path) -> None:
    ds = PICODataset(SurgRIPESplit(synth_root, "LND", "TRAIN"), config=DataConfig(image_size=64), cache_dir=tmp_path)
    batch = next(iter(DataLoader(ds, batch_size=4)))
    torch.save({k: v for k, v in batch.items() if isinstance(v, torch.Tensor)}, tmp_path / "batch.pt")
    port = free_port()
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    procs = [
        subprocess.Popen(machine(r, port, tmp_path / "batch.pt", tmp_path), cwd=tmp_path, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        for r in (1, 0)  # the worker machine first: it waits for the main one
    ]  # fmt: skip
    outputs = []
    for p in procs:
        try:
            outputs.append(p.communicate(timeout=600)[0])
        finally:
            p.kill()
    for p, out in zip(procs, outputs, strict=True):
        assert p.returncode == 0, out[-4000:]
    ranks = [torch.load(tmp_path / f"rank{r}.pt", weights_only=True) for r in (0, 1)]
    assert [r["world_size"] for r in ranks] == [2, 2] and [r["rank"] for r in ranks] == [0, 1]
    for key, value in ranks[0]["state"].items():
        assert torch.equal(value, ranks[1]["state"][key]), key
    torch.manual_seed(0)
    initial = PICO("resnet18").state_dict()
    changed = [k for k, v in ranks[0]["state"].items() if v.dtype.is_floating_point and not torch.equal(v, initial[k])]
    assert len(changed) > 10  # the step moved the weights, identically on both machines
