"""Run directories (pure): one rule for a previous run, and who may write to a run.

A new run in a folder that holds one keeps the previous run as `<folder>.N` (the first free N: one
rename, nothing copied or deleted), so a new config never silently continues an old run; `--resume`
continues the run there instead. A launch running in the folder (its lock in `launches/`) is joined
only by a launch of the other role.
"""
from __future__ import annotations

from pathlib import Path

from sugarl_ros.core.supervisor import live_launches


class RunInUse(ValueError):
    """A run directory a running launch writes to, which another launch must not take or move."""


def holds_run(path: Path) -> bool:
    """Whether `path` holds a launch's run (the config.yaml every launch writes first), or runs of one
    (a demo's parts, an experiment's seeds) in its subdirectories."""
    return (path / "config.yaml").is_file() or (path.is_dir() and any((d / "config.yaml").is_file() for d in path.iterdir()))


def set_aside(path: Path, holds=holds_run) -> Path | None:
    """Keep a previous run in `path` as `<path>.N`, the first N = 1, 2, ... not taken (one rename: nothing
    is copied or lost), so that a new run starts empty there; None when `path` holds no run (`holds`)."""
    if not holds(path):
        return None
    n = 1
    while path.with_name(f"{path.name}.{n}").exists():
        n += 1
    kept = path.with_name(f"{path.name}.{n}")
    path.rename(kept)
    return kept


def start_or_resume(path: Path, resume: bool, what: str = "run", only: str | None = None) -> str:
    """Make `path` ready for a fresh run (a previous one set aside) or, with `resume`, for continuing the
    one there; returns the sentence that says which. A launch running there now is joined by a launch
    of the other role (`only`: `--only learner`, then `--only actors`, on one machine); anything else
    raises RunInUse: two launches of one role would write the same bags and checkpoints."""
    live = live_launches(path)
    if live:
        running = ", ".join(f"launcher pid {e['pid']} in {e['dir']} (--only {e['only']})" if e["only"] != "all" else
                            f"launcher pid {e['pid']} in {e['dir']}" for e in live)
        if only is not None and all(e["dir"] == str(path) and e["only"] not in (only, "all") for e in live):
            return f"joining the launch running in {path} ({running})"
        raise RunInUse(f"a launch is running in {path} ({running}): a second one would write the same bags and "
                       "checkpoints; stop it first, or give this run another name (--set name=...)")
    if resume:
        if holds_run(path):
            return f"resuming the {what} in {path} (--resume): its bags and checkpoint are continued"
        return f"{what} in {path}: nothing there to resume, so it starts fresh"
    kept = set_aside(path)
    return (f"fresh {what} in {path}" if kept is None else
            f"fresh {what} in {path}; the previous one there is kept as {kept} (--resume continues a {what} instead)")
