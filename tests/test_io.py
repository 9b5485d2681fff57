"""pico_dist.io.atomic_write: the whole new file or the old one, never a torn one, and no temporary left over."""

from __future__ import annotations

import pytest

from pico_dist.io import atomic_write


def test_atomic_write_replaces_the_file_and_creates_the_folder(tmp_path) -> None:
    path = tmp_path / "sub" / "x.bin"
    assert atomic_write(path, lambda f: f.write(b"one")) == path
    atomic_write(path, lambda f: f.write(b"two"))
    assert path.read_bytes() == b"two"
    assert [p.name for p in path.parent.iterdir()] == ["x.bin"]


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path) -> None:
    path = tmp_path / "x.bin"
    path.write_bytes(b"old")

    def fail(f) -> None:
        f.write(b"half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        atomic_write(path, fail)
    assert path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["x.bin"]
