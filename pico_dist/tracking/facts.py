"""What a run records about where it ran: versions, host and git commit (the run's tags), and whether MLflow samples
the machine's system metrics (CPU, memory, GPU) during the run."""

from __future__ import annotations

import importlib.util
import platform
import subprocess
import warnings
from typing import Any


def system_metrics_choice(
    setting: bool | None, cuda: bool, have_psutil: bool, have_pynvml: bool
) -> tuple[bool | None, str | None]:
    """(``log_system_metrics`` for ``mlflow.start_run``, a warning or None). ``setting`` None (auto): on when
    training on a GPU, else left to MLflow (``$MLFLOW_ENABLE_SYSTEM_METRICS_LOGGING``, off by default). MLflow
    needs psutil (CPU, memory, disk, network) and nvidia-ml-py for the GPU's utilisation and memory."""
    wanted = setting if setting is not None else (True if cuda else None)
    if wanted and not have_psutil:
        return False, "tracking.system_metrics: psutil is not installed, so no system metrics (pip install psutil)"
    if wanted and cuda and not have_pynvml:
        return wanted, "tracking.system_metrics: nvidia-ml-py is not installed, so no GPU metrics"
    return wanted, None


def resolve_system_metrics(setting: bool | None, cuda: bool) -> bool | None:
    """`system_metrics_choice` with what this environment has installed; warns when something is missing."""
    have = {m: importlib.util.find_spec(m) is not None for m in ("psutil", "pynvml")}
    choice, warning = system_metrics_choice(setting, cuda, have["psutil"], have["pynvml"])
    if warning:
        warnings.warn(warning, stacklevel=2)
    return choice


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5, check=False)
        return out.stdout.strip() or "unknown"
    except OSError:
        return "unknown"


def system_facts(world_size: int, device: str, mixed_precision: str, distributed_type: str) -> dict[str, Any]:
    import accelerate
    import torch
    import torchvision

    return {
        "world_size": world_size,
        "device": device,
        "distributed_type": distributed_type,
        "mixed_precision": mixed_precision,
        "torch_version": torch.__version__,
        "torchvision_version": torchvision.__version__,
        "accelerate_version": accelerate.__version__,
        "python_version": platform.python_version(),
        "hostname": platform.node(),
        "git_commit": git_commit(),
    }
