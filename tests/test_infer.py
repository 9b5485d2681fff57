"""`pico-dist infer` and the organisers' Estimator on an exported folder: poses in the organisers' layout, a bad
image reported by name and skipped, a video round trip, and the Estimator giving the same pose as infer."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest

from pico_dist.cli import main
from pico_dist.geometry.so3 import is_rotation_array
from pico_dist.infer.harness import MODEL_DIR_ENV, Estimator
from pico_dist.infer.runtime import PoseRuntime


def _images(synth_root, folder, bad: bool = False):
    folder.mkdir()
    for p in sorted((synth_root / "LND" / "TEST" / "image").glob("*.png")):
        shutil.copy(p, folder / p.name)
    if bad:
        (folder / "7.png").write_bytes(b"not a png")
    return folder


def test_infer_writes_poses_and_skips_a_bad_image(exported_model, synth_root, tmp_path, capsys) -> None:
    images = _images(synth_root, tmp_path / "images", bad=True)
    out = tmp_path / "out"
    args = ["infer", "--model", str(exported_model.model_dir), "--images", str(images), "--out", str(out)]
    assert main([*args, "--batch-size", "3"]) == 0
    printed = capsys.readouterr()
    assert f"skipped {images / '7.png'}: cannot be decoded as an image" in printed.err + printed.out
    assert "FPS" in printed.out and "pose_int8.onnx" in printed.out
    poses = sorted(p.stem for p in (out / "pose").glob("*.npy"))
    assert poses == ["0", "1", "2", "3"] and sorted(p.stem for p in (out / "vis").glob("*.png")) == poses
    P = np.stack([np.load(out / "pose" / f"{n}.npy") for n in poses])
    assert P.shape == (4, 3, 4) and P.dtype == np.float64 and is_rotation_array(P[:, :, :3]).all()
    assert (P[:, 2, 3] > 0).all()  # in front of the camera
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 4 and summary["skipped"] == [
        ["7", f"{images / '7.png'}: cannot be decoded as an image"]
    ]


@pytest.mark.slow
def test_a_video_round_trip(exported_model, synth_root, tmp_path) -> None:
    frames = [
        cv2.imread(str(p))
        for s in ("TEST", "TEST_OCC")
        for p in sorted((synth_root / "LND" / s / "image").glob("*.png"))
    ]
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (960, 540))
    for f in frames:
        writer.write(f)
    writer.release()
    out = tmp_path / "out"
    args = ["infer", "--model", str(exported_model.model_dir), "--video", str(video), "--out", str(out)]
    assert main([*args, "--precision", "fp32"]) == 0
    assert sorted(int(p.stem) for p in (out / "pose").glob("*.npy")) == list(range(len(frames)))
    cap = cv2.VideoCapture(str(out / "clip_pose.mp4"))
    n, size = 0, None
    while True:
        ok, img = cap.read()
        if not ok:
            break
        n, size = n + 1, img.shape
    assert n == len(frames) and size == (540, 960, 3)
    assert json.loads((out / "summary.json").read_text())["video"] == str(out / "clip_pose.mp4")


def test_the_estimator_gives_infers_pose(exported_model, synth_root, tmp_path, monkeypatch) -> None:
    monkeypatch.delenv(MODEL_DIR_ENV, raising=False)
    with pytest.raises(OSError, match=MODEL_DIR_ENV):
        Estimator()
    monkeypatch.setenv(MODEL_DIR_ENV, str(exported_model.model_dir))
    estimator = Estimator()  # what the organisers' run.py does
    image = synth_root / "LND" / "TEST" / "image" / "2.png"
    P = estimator.predict(str(image))
    assert P.shape == (3, 4) and P.dtype == np.float64
    runtime = PoseRuntime(exported_model.model_dir)
    rgb = cv2.cvtColor(cv2.imread(str(image)), cv2.COLOR_BGR2RGB)
    assert np.allclose(P, runtime.estimate([rgb])[0].P, atol=1e-6)
    with pytest.raises(ValueError, match="cannot be decoded"):
        estimator.predict(str(tmp_path / "missing.png"))


def test_sessions_do_not_spin_after_a_run(exported_model, synth_root) -> None:
    """The detector and the pose graph run one after the other: neither session's threads may spin on after its
    run (spinning doubled the pair's time at batch 1 here); a session's thread count is its own."""
    from pico_dist.infer.session import ort_session

    runtime = PoseRuntime(exported_model.model_dir)
    one_thread = ort_session(runtime.pose_file, threads=1)
    for session in (runtime.pose_session, runtime.detector_session, one_thread):
        assert session.get_session_options().get_session_config_entry("session.intra_op.allow_spinning") == "0"
    assert one_thread.get_session_options().intra_op_num_threads == 1
    spinning = ort_session(runtime.pose_file, threads=1, spinning=True)  # what benchmarks/ort_spinning.py compares
    assert spinning.get_session_options().get_session_config_entry("session.intra_op.allow_spinning") == "1"
    image = synth_root / "LND" / "TEST" / "image" / "2.png"
    rgb = cv2.cvtColor(cv2.imread(str(image)), cv2.COLOR_BGR2RGB)
    assert is_rotation_array(runtime.estimate([rgb])[0].P[:, :3])
