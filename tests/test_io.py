"""pico_dist.io: atomic_write gives the whole new file or the old one, never a torn one, and no temporary left over;
atomic_link gives a second name to a file (best.pt for this epoch's last.pt) that later writes do not disturb."""

from __future__ import annotations

import os

import pytest

from pico_dist.io import atomic_link, atomic_write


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


def test_atomic_link_names_the_same_file_and_survives_the_source_being_replaced(tmp_path) -> None:
    last, best = tmp_path / "last.pt", tmp_path / "best.pt"
    atomic_write(last, lambda f: f.write(b"epoch 1"))
    assert atomic_link(last, best) == best
    assert best.read_bytes() == b"epoch 1" and os.path.samefile(last, best)  # one file on disk, two names
    atomic_write(last, lambda f: f.write(b"epoch 2"))  # the next epoch's last: best keeps epoch 1
    assert best.read_bytes() == b"epoch 1" and last.read_bytes() == b"epoch 2"
    atomic_link(last, best)  # an improvement later replaces best
    assert best.read_bytes() == b"epoch 2"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["best.pt", "last.pt"]


def test_atomic_link_copies_where_hard_links_fail(tmp_path, monkeypatch) -> None:
    last, best = tmp_path / "last.pt", tmp_path / "best.pt"
    last.write_bytes(b"weights")

    def no_links(*_args) -> None:
        raise OSError(1, "Operation not permitted")

    monkeypatch.setattr(os, "link", no_links)
    atomic_link(last, best)
    assert best.read_bytes() == b"weights" and not os.path.samefile(last, best)
