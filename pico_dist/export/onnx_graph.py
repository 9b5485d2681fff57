"""The exported graphs and the ONNX Runtime sessions that run them.

`PoseGraph` is PICO without its decoder (the paper's real-time path) with tensor outputs: ``rot_raw`` (B,9), the raw
rotation values (ONNX has no SVD: `pico_dist.geometry.pose_encoding.predicted_pose` projects them beside the graph),
or for the 6D head ``R`` (B,3,3) (Gram-Schmidt exports), then ``xy`` (B,2) and ``z`` (B,) as the network gives them.
Both graphs are exported with torch's dynamo exporter (the legacy one fails on the pose branch's adaptive pooling,
docs/design/stack.md) with a dynamic batch axis, and written as one self-contained ``.onnx`` file (no ``.onnx.data``
beside it, so that copying or logging the file carries the weights; fine under protobuf's 2 GB limit: ResNet-50 is
~100 MB).
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Sequence
from pathlib import Path

import torch
from torch import Tensor, nn

from pico_dist.models import PICO

#: ONNX opset of the exported graphs (what onnxruntime >= 1.20 runs; QDQ per-channel needs >= 13).
OPSET = 18


class PoseGraph(nn.Module):
    """``forward(image (B,3,S,S))`` -> (rot (B,9) raw values, or (B,3,3) R for the 6D head; xy (B,2); z (B,) z
    target) through `PICO.forward_pose`."""

    def __init__(self, model: PICO):
        super().__init__()
        self.model = model.eval()
        self.rotation = model.pose.rotation

    @staticmethod
    def names_for(rotation: str) -> tuple[str, str, str]:
        """The graph's output names for a ``9d`` or ``6d`` rotation head."""
        return ("rot_raw" if rotation == "9d" else "R", "xy", "z")

    @property
    def output_names(self) -> tuple[str, str, str]:
        return self.names_for(self.rotation)

    def forward(self, image: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        out = self.model.forward_pose(image)
        return (out["rot_raw"] if self.rotation == "9d" else out["R"]), out["xy"], out["z"]


def export_onnx(
    module: nn.Module,
    example: Tensor,
    path: str | Path,
    input_name: str,
    output_names: Sequence[str],
    verbose: bool = False,
) -> Path:
    """Export ``module`` (eval mode, fp32 weights) on ``example`` (B,...), B >= 2 so the batch axis stays symbolic, to
    one ``.onnx`` file with a dynamic batch axis. The dynamo exporter's progress lines are shown only with
    ``verbose``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    module = module.eval().float()
    batch = torch.export.Dim("batch", min=1, max=4096)
    sink = io.StringIO()
    with torch.no_grad(), contextlib.redirect_stdout(sink):
        torch.onnx.export(
            module,
            (example.contiguous(),),
            str(path),
            dynamo=True,
            external_data=False,
            opset_version=OPSET,
            input_names=[input_name],
            output_names=list(output_names),
            dynamic_shapes=({0: batch},),
            verbose=verbose,
        )
    if verbose:
        print(sink.getvalue(), end="")
    Path(f"{path}.data").unlink(missing_ok=True)  # an older export's weights: the file is self-contained now
    return path


def export_pose(model: PICO, path: str | Path, image_size: int) -> Path:
    """The decoder-free pose graph of ``model`` as ``path`` (input ``image`` (B,3,S,S))."""
    graph = PoseGraph(model)
    return export_onnx(graph, torch.zeros(2, 3, image_size, image_size), path, "image", graph.output_names)
