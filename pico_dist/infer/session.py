"""ONNX Runtime sessions of the exported graphs: providers (CUDA when present), threads, running the pose graph.

The CUDA provider is used when the installed onnxruntime has it (the ``onnxruntime-gpu`` package) and a GPU is
visible; otherwise the CPU provider. Nothing here needs PyTorch except the tensors `run_pose` returns for decoding.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch import Tensor


def available_providers(prefer_cuda: bool = True) -> list[str]:
    """ONNX Runtime execution providers to use: CUDA first when this onnxruntime has it and a GPU is visible (the
    ``onnxruntime-gpu`` package), then the CPU."""
    import onnxruntime as ort

    have = ort.get_available_providers()
    cuda = prefer_cuda and "CUDAExecutionProvider" in have and os.environ.get("CUDA_VISIBLE_DEVICES", "0") != ""
    return (["CUDAExecutionProvider"] if cuda else []) + ["CPUExecutionProvider"]


def ort_session(
    path: str | Path, threads: int | None = None, providers: Sequence[str] | None = None, spinning: bool = False
):
    """An onnxruntime InferenceSession of ``path`` with all graph optimisations, ``threads`` intra-op threads (None:
    onnxruntime's default, one per core) and ``providers`` (default `available_providers`).

    Its threads do not spin once a run ends unless ``spinning`` (``session.intra_op.allow_spinning``): the detector
    and the pose graph run one after the other on every batch, and with spinning on, the threads of the session
    that just ran spin on for a while and take the cores from the next one — `benchmarks/ort_spinning.py` measures
    the pair both ways (benchmarks/results/ort_spinning.json). (One pool shared by all sessions is not an option:
    onnxruntime then refuses every session made with a pool of its own, its quantiser's included.)"""
    import onnxruntime as ort

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: ONNX file does not exist")
    so = ort.SessionOptions()
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    if threads is not None:
        so.intra_op_num_threads = threads
        so.inter_op_num_threads = 1
    so.add_session_config_entry("session.intra_op.allow_spinning", "1" if spinning else "0")
    so.log_severity_level = 3  # errors only
    try:
        return ort.InferenceSession(str(path), so, providers=list(providers or available_providers()))
    except Exception as e:  # noqa: BLE001 - onnxruntime raises its own exception types
        raise ValueError(f"{path}: onnxruntime cannot load it ({type(e).__name__}: {str(e).splitlines()[0]})") from e


def run_pose(session, images: np.ndarray) -> dict[str, Tensor]:
    """The pose graph on images (B,3,S,S) float32 -> its outputs by name, as tensors (``rot_raw`` or ``R``, ``xy``,
    ``z``), ready for `predicted_pose`."""
    names = [o.name for o in session.get_outputs()]
    values = session.run(names, {session.get_inputs()[0].name: np.ascontiguousarray(images, dtype=np.float32)})
    return {n: torch.from_numpy(v) for n, v in zip(names, values, strict=True)}
