"""Atomic file writes (and links) shared by the data cache and the checkpoints (``data`` must not import ``train``),
and whole folders written or not at all (`staged_folder`: a data set, an export) that never replace a folder nobody
asked to replace (`refuse_non_empty`)."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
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


#: The file inside a folder that a command is still writing (or was killed writing): the folder is not usable.
INCOMPLETE_MARKER = "INCOMPLETE"


def refuse_non_empty(target: str | Path, what: str, overwrite: bool) -> Path:
    """``target`` as a Path when a command may write ``what`` there: it does not exist, is an empty folder, or
    ``overwrite`` is set and it is a folder. Otherwise FileExistsError naming it (nothing is touched)."""
    target = Path(target)
    if target.exists() and not target.is_dir():
        raise FileExistsError(f"{target}: is a file, not a folder; {what} needs a new or empty folder")
    if target.is_dir() and any(target.iterdir()) and not overwrite:
        raise FileExistsError(
            f"{target}: exists and is not empty; {what} writes only into a new or empty folder "
            "(--overwrite replaces it)"
        )
    return target


def _umask() -> int:
    """This process's umask (read by setting it, then restoring it)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextmanager
def staged_folder(target: str | Path, what: str, overwrite: bool = False) -> Iterator[Path]:
    """Write a whole folder or nothing: yields a new sibling ``.<name>.partial-<id>/`` (holding `INCOMPLETE_MARKER`)
    to fill; when the block ends without an error it replaces ``target`` in one rename (an old ``target``, allowed by
    ``overwrite``, is moved aside first and then removed). An error removes the staging folder and leaves ``target``
    as it was; a killed process leaves only the marked staging folder beside it. `refuse_non_empty` is checked
    before anything is written."""
    target = refuse_non_empty(target, what, overwrite).absolute()
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.partial-"))
    staging.chmod(0o777 & ~_umask())  # mkdtemp makes it 0700; the folder it becomes is an ordinary one
    (staging / INCOMPLETE_MARKER).write_text(f"{what} was still writing this folder (or was stopped doing so)\n")
    try:
        yield staging
        (staging / INCOMPLETE_MARKER).unlink()
        old = None
        if target.exists():
            old = target.with_name(f".{target.name}.old-{os.getpid()}")
            os.replace(target, old)
        os.replace(staging, target)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
