"""Durable file writes: what survives a power cut once the call returns (pure: no ROS, no torch)."""
from __future__ import annotations

import os
from pathlib import Path


def fsync_dir(path: str | Path) -> None:
    """Flush a directory's entries (a rename or a new file in it) to disk; a filesystem that cannot
    open or sync a directory is skipped, as the data files themselves are already synced."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
