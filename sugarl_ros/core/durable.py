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


class CounterFile:
    """Integers that survive a restart, a SIGKILL included: a small JSON object overwritten in place by one
    fixed-size write per `save` (a rename per step would cost more than the step), valid JSON at any time.

    counters = CounterFile(path, ("sim_time_ns", "episode_id"))
    counters.load()      # {"sim_time_ns": ..., "episode_id": ...}, None when there is no file yet
    counters.save(sim_time_ns=..., episode_id=...)
    """

    def __init__(self, path: str | Path, fields: tuple[str, ...], hint: str = "delete it to start from 0") -> None:
        self.path, self.fields, self.hint = Path(path), tuple(fields), hint
        self._template = ("{" + ", ".join(f'"{name}": %-20d' for name in self.fields) + "}\n").encode()
        self._fd: int | None = None

    def load(self) -> dict[str, int] | None:
        """The saved values; None without a file; ValueError naming the file when it is damaged."""
        import json

        try:
            state = json.loads(self.path.read_text())
        except FileNotFoundError:
            return None
        except (OSError, ValueError) as exc:
            raise ValueError(f"state_file {self.path} is damaged ({exc}); {self.hint}") from exc
        if not isinstance(state, dict):
            raise ValueError(f"state_file {self.path} is damaged (not a JSON object); {self.hint}")
        for name in self.fields:
            value = state.get(name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise ValueError(f"state_file {self.path}: {name} must be an integer >= 0, got {value!r}; {self.hint}")
        return {name: state[name] for name in self.fields}

    def save(self, **values: int) -> None:
        if self._fd is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        os.pwrite(self._fd, self._template % tuple(int(values[name]) for name in self.fields), 0)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
