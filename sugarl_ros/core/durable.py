"""Durable file writes: what survives a power cut once the call returns (pure: no ROS, no torch)."""
from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import BinaryIO, Callable


def fsync_dir(path: str | Path) -> None:
    """Flush a directory's entries (a rename or a new file in it) to disk; a directory that cannot be
    opened (a filesystem without directory handles) is skipped, a failed fsync raises OSError."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_atomically(path: str | Path, write: Callable[[BinaryIO], object]) -> None:
    """Replace `path` so that a reader, or the disk after a crash, holds the old file or the new one and
    never a part of either: `write(f)` fills a temporary file beside it, which is flushed, fsynced and
    renamed over `path`, then the directory is synced. A failure (OSError of a full or read-only disk,
    or `write`'s own) removes the temporary file, leaves `path` as it was, and is raised."""
    path = os.fspath(path)
    tmp = f"{path}.tmp-{os.getpid()}"
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    with contextlib.suppress(OSError):   # the file itself is synced and in place
        fsync_dir(os.path.dirname(os.path.abspath(path)))


def write_text_atomically(path: str | Path, text: str) -> None:
    """`write_atomically` of a UTF-8 text."""
    write_atomically(path, lambda f: f.write(text.encode("utf-8")))
