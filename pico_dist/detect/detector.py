"""The trained crop detector in PyTorch: load and save it, run it on frames, and use it as a crop box source.

``detector.pt`` holds ``{"state": state dict, "config": DetectorConfig as a dict, "iou": per-split IoU}`` (loaded
with ``weights_only=True``). The ONNX path (`pico_dist.infer`) runs the exported `DetectorGraph` and the same
`pico_dist.detect.boxes` functions, so both give the same boxes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pico_dist.data.crop import BoxSource
from pico_dist.detect.boxes import Candidate, best_candidate, candidates_from_prob, expand_box, full_frame_box
from pico_dist.detect.model import DetectorGraph, JointSegNet, detector_input
from pico_dist.io import atomic_write


@dataclass(frozen=True)
class DetectorConfig:
    """The detector and its training. input_width/height: the frame resized to this (multiples of 16; 960x540
    frames keep their aspect at 256x144); width: channels of the first layer; threshold: probability above which a
    map cell is the joint; join_px: regions closer than this (input px) are one candidate."""

    input_width: int = 256
    input_height: int = 144
    # width 16 localises no better in the same training time and runs slower: benchmarks/detector_choice.py
    # (benchmarks/results/detector_choice.json; docs/realtime.md, "The crop detector")
    width: int = 8
    epochs: int = 30
    batch_size: int = 8
    lr: float = 3e-3
    weight_decay: float = 1e-4
    threshold: float = 0.5
    join_px: int = 3
    val_fraction: float = 0.1
    seed: int = 0
    augment_scale: float = 0.25  # random zoom by up to ±25 % (and flips, shifts, brightness/contrast)
    augment_shift: float = 0.15  # random shift by up to 15 % of the frame

    @property
    def input_size(self) -> tuple[int, int]:
        return (self.input_width, self.input_height)

    def __post_init__(self) -> None:
        if self.input_width % 16 or self.input_height % 16 or min(self.input_width, self.input_height) <= 0:
            raise ValueError(f"detector input size must be positive multiples of 16, got {self.input_size}")


class Detector:
    """A trained `JointSegNet` with its config: ``candidates(rgbs)`` per frame, most confident first."""

    def __init__(self, net: JointSegNet, config: DetectorConfig):
        self.net = net.eval()
        self.config = config

    @torch.no_grad()
    def probabilities(self, frames: np.ndarray) -> np.ndarray:
        """Resized frames (B,H_in,W_in,3) uint8 (`detector_input`) -> joint probability maps (B,h,w) float32."""
        return DetectorGraph(self.net)(torch.from_numpy(np.ascontiguousarray(frames)))[:, 0].numpy()

    def candidates(self, rgbs: Sequence[np.ndarray]) -> list[list[Candidate]]:
        """Frames (each (H,W,3) uint8 RGB) -> their candidate boxes (full-frame pixel edges), most confident first."""
        probs = self.probabilities(detector_input(list(rgbs), self.config.input_size))
        return [self.from_prob(p, (f.shape[1], f.shape[0])) for p, f in zip(probs, rgbs, strict=True)]

    def from_prob(self, prob: np.ndarray, frame_size: tuple[int, int]) -> list[Candidate]:
        c = self.config
        return candidates_from_prob(prob, c.input_size, frame_size, c.threshold, c.join_px)


def save_detector(path: str | Path, net: JointSegNet, config: DetectorConfig, iou: dict[str, Any]) -> Path:
    payload = {"state": net.state_dict(), "config": asdict(config), "iou": iou}
    return atomic_write(path, lambda f: torch.save(payload, f))


def load_detector(path: str | Path) -> Detector:
    """A detector from ``detector.pt`` (or a folder holding one); one-line errors naming the file."""
    path = Path(path)
    if path.is_dir():
        path = path / "detector.pt"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: detector file does not exist (train one with `pico-dist train-detector`)")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
        config = DetectorConfig(**payload["config"])
        net = JointSegNet(config.width)
        net.load_state_dict(payload["state"])
    except Exception as e:  # noqa: BLE001 - a foreign or stale file fails in many ways
        raise ValueError(f"{path}: not a pico_dist detector ({type(e).__name__}: {str(e).splitlines()[0]})") from e
    return Detector(net, config)


def detector_box_source(detector: Detector, margin_px: float, square: bool) -> BoxSource:
    """A crop box source (`pico_dist.data.crop.BoxSource`) from the detector: the most confident candidate's box
    plus ``margin_px`` (squared when ``square``), as the training crops are built from the mask; the whole frame when
    nothing is detected. The mask argument is ignored."""

    def source(rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
        best = best_candidate(detector.candidates([rgb])[0])
        if best is None:
            return full_frame_box((rgb.shape[1], rgb.shape[0]))
        return expand_box(best.box, margin_px, square)

    return source
