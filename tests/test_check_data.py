"""`pico-dist check-data`: a clean organisers' layout passes; each kind of corruption is named by file."""

from __future__ import annotations

import shutil

import cv2
import numpy as np

from pico_dist.cli import main


def test_clean_layout_passes(organisers_root, capsys) -> None:
    assert main(["check-data", str(organisers_root)]) == 0
    out = capsys.readouterr().out
    assert "LND" in out and "TRAIN" in out and "960x540" in out and "no problems found" in out


def test_corruptions_are_named(organisers_root, tmp_path, capsys) -> None:
    root = tmp_path / "bad"
    shutil.copytree(organisers_root, root)
    d = root / "LND" / "TRAIN"
    (d / "pose" / "1.npy").unlink()  # missing pose
    np.save(d / "pose" / "2.npy", np.eye(3))  # 3x3 where 3x4 belongs
    P = np.load(d / "pose" / "3.npy")
    P[:, :3] *= 1.5
    np.save(d / "pose" / "3.npy", P)  # not a rotation
    (d / "image" / "4.png").write_bytes(b"not a png")  # unreadable image
    cv2.imwrite(str(d / "mask" / "6.png"), np.zeros((540, 960), np.uint8))  # empty mask
    assert main(["check-data", str(root)]) == 1
    out = capsys.readouterr().out
    assert f"{d / 'pose' / '1.npy'}: pose file is missing" in out  # the path the missing file would have
    assert "pose/2.npy: pose has shape (3, 3), expected (3, 4)" in out
    assert "pose/3.npy: R is not orthonormal" in out
    assert "image/4.png: image cannot be decoded" in out
    assert "mask/6.png: mask is empty" in out
    assert "TEST" in out  # the untouched split is still reported
    problems = out.split("problem(s):")[1].strip().splitlines()
    assert len(problems) == 5  # the scaled R is "not orthonormal"; its det (3.4 > 0) is no reflection


def test_missing_config_and_model(organisers_root, tmp_path, capsys) -> None:
    root = tmp_path / "bad2"
    shutil.copytree(organisers_root, root)
    (root / "LND" / "TEST" / "config.yaml").unlink()
    (root / "LND" / "TEST" / "joint.npy").unlink()
    assert main(["check-data", str(root)]) == 1
    out = capsys.readouterr().out
    assert "TEST/config.yaml: config.yaml is missing" in out
    assert "TEST/joint.npy: 3D model (joint.npy) is missing" in out


def test_missing_image_and_mask_are_named_with_the_splits_suffix(organisers_root, tmp_path, capsys) -> None:
    root = tmp_path / "jpg"
    shutil.copytree(organisers_root, root)
    d = root / "LND" / "TRAIN"
    for png in (d / "image").glob("*.png"):  # this split ships JPEG images, PNG masks
        cv2.imwrite(str(png.with_suffix(".jpg")), cv2.imread(str(png)))
        png.unlink()
    (d / "image" / "5.jpg").unlink()
    (d / "mask" / "7.png").unlink()
    assert main(["check-data", str(root)]) == 1
    out = capsys.readouterr().out
    assert f"{d / 'image' / '5.jpg'}: image file is missing" in out
    assert f"{d / 'mask' / '7.png'}: mask file is missing" in out


def test_not_a_root(tmp_path, capsys) -> None:
    assert main(["check-data", str(tmp_path)]) == 1
    assert "no <TOOL>/<SPLIT>/ folders" in capsys.readouterr().err


def test_a_file_is_not_a_root(tmp_path, capsys) -> None:
    f = tmp_path / "data.zip"
    f.write_bytes(b"PK")
    assert main(["check-data", str(f)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: {f}: is a file, not a data folder (expected <root>/<TOOL>/<SPLIT>/image/0.png ...)"]


def test_synthetic_data_passes_check_data(synth_root, tmp_path, capsys) -> None:
    assert main(["check-data", str(synth_root)]) == 0
    out = tmp_path / "s"
    assert main(["synth", "--out", str(out), "--tools", "MBF", "--train", "2", "--test", "1", "--test-occ", "1"]) == 0
    assert main(["check-data", str(out)]) == 0
    text = capsys.readouterr().out
    assert "MBF" in text and "TEST_OCC" in text and "no problems found" in text
