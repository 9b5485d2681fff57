"""The reader loads the organisers' layout as it is: plain integer names, 3x4 poses, config.yaml keys."""

from __future__ import annotations

import re
import shutil

import cv2
import numpy as np
import pytest
from helpers import OPENCV_CONFIG, box_points, write_organisers_layout

from pico_dist.constants import OFFICIAL_DIAMETER_MM, official_K
from pico_dist.data.surgripe import DataError, SurgRIPESplit, bbox_diagonal_mm, read_camera_config


def test_reads_organisers_layout(organisers_root) -> None:
    split = SurgRIPESplit(organisers_root, "LND", "TRAIN")
    assert len(split) == 12
    s = split[3]
    assert s.rgb.shape == (540, 960, 3) and s.rgb.dtype == np.uint8
    assert s.mask.shape == (540, 960) and s.mask.dtype == bool and s.mask.any()
    assert s.pose.shape == (3, 4) and s.pose.dtype == np.float64
    np.testing.assert_allclose(s.K, official_K("LND"))
    assert split.model_points.shape == (4000, 3)
    assert split.diameter_mm == OFFICIAL_DIAMETER_MM["LND"]


def test_natural_sort_pairs_frames(organisers_root) -> None:
    split = SurgRIPESplit(organisers_root, "LND", "TRAIN")
    assert split.names == [str(i) for i in range(12)]  # 2 before 10
    for i in (2, 10, 11):
        assert split[i].name == str(i)
        assert split[i].pose[0, 3] == pytest.approx(-20.0 + i)  # conftest encodes the index in t_x


def test_diameter_of_unknown_tool_is_bbox_diagonal(tmp_path) -> None:
    write_organisers_layout(tmp_path, tool="XYZ", splits=("TRAIN",), n=2)
    split = SurgRIPESplit(tmp_path, "XYZ", "TRAIN")
    assert split.diameter_mm == pytest.approx(bbox_diagonal_mm(box_points(4000, 0)))
    assert split.diameter_mm == pytest.approx(np.linalg.norm([12, 5, 4]), rel=0.02)


def test_plain_yaml_config(tmp_path) -> None:
    cfg = tmp_path / "config.yaml"
    cfg.write_text("cam:\n  camera_matrix:\n    data: [1, 0, 2, 0, 3, 4, 0, 0, 1]\n  dist_coeff: null\n")
    K, dist, model = read_camera_config(cfg)
    np.testing.assert_array_equal(K, [[1, 0, 2], [0, 3, 4], [0, 0, 1]])
    assert dist is None and model == "joint.npy"


def test_bad_pose_names_the_file(organisers_root, tmp_path) -> None:
    root = tmp_path / "copy"
    shutil.copytree(organisers_root, root)
    bad = root / "LND" / "TRAIN" / "pose" / "4.npy"
    np.save(bad, np.eye(3))
    split = SurgRIPESplit(root, "LND", "TRAIN")
    with pytest.raises(DataError, match=r"4\.npy.*shape \(3, 3\)"):
        split[4]


def test_missing_pose_is_an_error(organisers_root, tmp_path) -> None:
    root = tmp_path / "copy"
    shutil.copytree(organisers_root, root)
    missing = root / "LND" / "TRAIN" / "pose" / "7.npy"
    missing.unlink()
    with pytest.raises(DataError, match=re.escape(f"{missing}: pose file is missing")):
        SurgRIPESplit(root, "LND", "TRAIN")


def test_missing_root_and_split_are_named(organisers_root, tmp_path) -> None:
    with pytest.raises(DataError, match=re.escape(f"{tmp_path / 'nope'}: data folder does not exist")):
        SurgRIPESplit(tmp_path / "nope", "LND", "TRAIN")
    with pytest.raises(DataError, match=r"LND/VAL: split folder does not exist \(found: TEST, TRAIN\)"):
        SurgRIPESplit(organisers_root, "LND", "VAL")


def test_opencv_config_written_by_opencv(tmp_path) -> None:
    """A config.yaml as cv2.FileStorage writes it (%YAML header, !!opencv-matrix) is read by cv2.FileStorage."""
    K = official_K("MBF")
    path = tmp_path / "config.yaml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.startWriteStruct("cam", cv2.FileNode_MAP)
    fs.write("camera_matrix", K)
    fs.write("dist_coeff", np.array([[0.1, -0.2, 0.0, 0.0, 0.05]]))
    fs.endWriteStruct()
    fs.release()
    assert path.read_text().startswith("%YAML")
    K_read, dist, model = read_camera_config(path)
    np.testing.assert_array_equal(K_read, K)
    np.testing.assert_array_equal(dist, [0.1, -0.2, 0.0, 0.0, 0.05])
    assert model == "joint.npy"


def test_organisers_opencv_config_with_3d_model_key(tmp_path) -> None:
    """conftest's OpenCV-style file has `dataset.3d_model` (a key OpenCV's own parser rejects) and a null
    dist_coeff: still read, through PyYAML with the !!opencv-matrix tag."""
    K = official_K("LND")
    path = tmp_path / "config.yaml"
    path.write_text(OPENCV_CONFIG.format(fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2]).replace("joint", "model"))
    K_read, dist, model = read_camera_config(path)
    np.testing.assert_allclose(K_read, K)
    assert dist is None and model == "model.npy"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("cam: [unclosed\n", "not valid YAML"),
        ("%YAML:1.0\n---\ncam: [unclosed\n", r"not valid YAML \(cv2.FileStorage: .*; PyYAML: .*\)"),
        ("%YAML:1.0\n---\ncam:\n   dist_coeff: null\n", "cam.camera_matrix: missing key"),
        ("cam:\n  camera_matrix:\n    data: [1, 2, 3]\n", "has 3 values, expected 9"),
        ("%YAML:1.0\n---\ncam:\n   camera_matrix:\n      data: [1, 2, 3]\n", "has 3 values, expected 9"),
    ],
)
def test_invalid_config_names_the_file(tmp_path, text: str, message: str) -> None:
    path = tmp_path / "config.yaml"
    path.write_text(text)
    with pytest.raises(DataError, match=re.escape(str(path)) + ": .*" + message):
        read_camera_config(path)
