"""Durable file writes: what survives a power cut once the call returns (pure: no ROS, no torch)."""
from __future__ import annotations

import os
from pathlib import Path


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
