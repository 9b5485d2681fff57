"""The crop detector: boxes from a probability map in full-frame pixel edges, the most confident of several
candidates, its IoU against the ground-truth box on the fixture, the ONNX graph giving PyTorch's boxes, and
``eval.box_source=detector``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pico_dist.data.surgripe import SurgRIPESplit
from pico_dist.detect.boxes import best_candidate, box_iou, candidates_from_prob, expand_box
from pico_dist.detect.data import tight_mask_box
from pico_dist.detect.detector import load_detector
from pico_dist.detect.model import detector_input
from pico_dist.infer.session import ort_session
from pico_dist.train.config import load_config
from pico_dist.train.evaluate import box_source_from_config

INPUT, FRAME = (256, 144), (960, 540)  # the detector's input, a SurgRIPE frame: 3.75x on both axes


def test_a_region_of_the_map_is_a_box_in_frame_pixel_edges() -> None:
    prob = np.zeros((36, 64), np.float32)  # stride 4 over the 256x144 input
    prob[10:14, 20:30] = 0.9  # map cells (stride 4) -> input px [80, 120) x [40, 56)
    (c,) = candidates_from_prob(prob, INPUT, FRAME)
    expected = np.array([80, 40, 120, 56]) * 3.75  # in frame px; the 0.5 level of the bilinear map: the cells' edges
    assert np.abs(c.box - expected).max() <= 3.75 and c.confidence == pytest.approx(0.9)
    assert box_iou(c.box, expected) > 0.9
    grown = expand_box(c.box, 30, square=True)
    assert grown[2] - grown[0] == pytest.approx(grown[3] - grown[1])


def test_the_most_confident_of_several_candidates_is_taken() -> None:
    prob = np.zeros((36, 64), np.float32)
    prob[5:9, 5:15] = 0.7  # e.g. a second shaft
    prob[20:26, 40:48] = 0.95  # the joint
    cands = candidates_from_prob(prob, INPUT, FRAME)
    assert len(cands) == 2 and [c.confidence for c in cands] == sorted([c.confidence for c in cands], reverse=True)
    best = best_candidate(cands)
    assert best.confidence == pytest.approx(0.95) and best.box[0] > 40 * 4 * 3.75 - 8
    assert best_candidate([]) is None


def test_the_detectors_iou_on_the_fixture(trained_detector, synth_root) -> None:
    iou = trained_detector.iou
    assert json.loads((trained_detector.path.parent / "detector.json").read_text())["iou"] == iou
    assert iou["TEST"]["frames"] == 4 and iou["TEST"]["detected"] == 1.0
    # 160 steps on 16 frames localise the joint (a box elsewhere has IoU 0); trained on the demo set for minutes it
    # reaches the paper's range (its YOLOv5: 0.77-0.89 on real data; docs/data.md, "The occluded split").
    assert iou["TEST"]["mean_iou"] >= 0.4 and iou["TEST"]["iou_50"] >= 0.25, trained_detector.table()
    assert iou["TEST_OCC"]["detected"] >= 0.5, trained_detector.table()
    # The boxes really are the ground truth's: recompute one frame's IoU through the public API.
    split = SurgRIPESplit(synth_root, "LND", "TEST")
    det = load_detector(trained_detector.path)
    s = split[0]
    best = best_candidate(det.candidates([s.rgb])[0])
    assert best is not None and box_iou(best.box, tight_mask_box(s.mask)) > 0.1


def test_the_onnx_detector_gives_pytorchs_map(exported_model, trained_detector, synth_root) -> None:
    det = load_detector(trained_detector.path)
    rgbs = [SurgRIPESplit(synth_root, "LND", "TEST_OCC")[i].rgb for i in range(2)]
    x = detector_input(rgbs, det.config.input_size)
    session = ort_session(exported_model.model_dir / "detector.onnx")
    onnx_prob = session.run(None, {"frames": x})[0][:, 0]  # uint8 frames in: normalised in the graph
    assert np.abs(onnx_prob - det.probabilities(x)).max() < 1e-4
    assert exported_model.spec.detector.iou == trained_detector.iou


def test_eval_box_source_detector(trained_detector, synth_root) -> None:
    cfg = load_config(None, ["eval.box_source=detector", f"eval.detector={trained_detector.path}", "data.square=true"])
    s = SurgRIPESplit(synth_root, "LND", "TEST")[1]
    box = box_source_from_config(cfg)(s.rgb, s.mask)
    assert box[2] - box[0] == pytest.approx(box[3] - box[1])  # squared, as the crops are
    assert box_iou(box, expand_box(tight_mask_box(s.mask), 30.0, True)) > 0.2
    with pytest.raises(ValueError, match="eval.box_source=detector needs eval.detector"):
        box_source_from_config(load_config(None, ["eval.box_source=detector"]))
