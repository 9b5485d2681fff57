"""Atomic file writes (and links) shared by the data cache and the checkpoints (``data`` must not import ``train``)."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO


def atomic_write(path: str | Path, write_fn: Callable[[BinaryIO], object]) -> Path:
    """Write ``path`` atomically: ``write_fn`` fills a temporary file in the same folder, which then replaces path.

    Readers (other DataLoader workers, ranks, a resumed run) see either the old file or the whole new one, never a
    torn one, even if the process is killed mid-write. On any error the temporary file is removed and the error
    propagates. Creates the parent folder. Returns path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write_fn(f)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_link(src: str | Path, path: str | Path) -> Path:
    """Make ``path`` a second name of the file ``src`` (a hard link; a copy where the file system has none), atomically.

    A checkpoint whose ``best`` is this epoch's ``last`` takes no second copy on disk: ``last`` is later replaced by
    `atomic_write` (a new file renamed over it), which leaves the file ``best`` names untouched. Returns path.
    """
    src, path = Path(src), Path(path)
    tmp = path.parent / f".{path.name}.{os.getpid()}.link"
    tmp.unlink(missing_ok=True)
    try:
        try:
            os.link(src, tmp)
        except OSError:  # no hard links here (some network or FUSE file systems): copy instead
            shutil.copyfile(src, tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
