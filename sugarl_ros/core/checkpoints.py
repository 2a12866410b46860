"""Checkpoint files of every agent family (pure: torch, no ROS): written atomically, read with a named error.

A checkpoint is a torch-saved dict whose `format` names the module that wrote it and a version
(`<module>/<version>`, e.g. `sugarl_ros.core.agents.drq/3`); a family reads only its own formats, and
a format it renamed is read as the new one (`aliases`), so saved checkpoints keep loading. Reading is
`torch.load(weights_only=True)`: a checkpoint holds tensors and plain values, never code.
"""
from __future__ import annotations

import os

import torch
import torch.nn as nn

from sugarl_ros.core.durable import write_atomically


class CheckpointError(ValueError):
    """A checkpoint that cannot be loaded; the message names the file and the reason."""


def write(state: dict, path: str | os.PathLike) -> None:
    """torch.save `state` to `path` atomically (`durable.write_atomically`): a reader never sees a
    half-written file, and a crash leaves the old file or the new one. A full disk raises OSError."""
    def save(f) -> None:
        try:
            torch.save(state, f)
        except RuntimeError as exc:   # torch's zip writer turns a failed write (a full disk) into a RuntimeError
            if isinstance(exc.__context__, OSError):
                raise OSError(exc.__context__.errno, exc.__context__.strerror) from exc
            raise

    write_atomically(os.fspath(path), save)


def load_state(path: str | os.PathLike) -> dict:
    """The dict saved at `path`; CheckpointError for a missing, damaged or foreign file."""
    path = os.fspath(path)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError as exc:
        raise CheckpointError(f"checkpoint {path}: no such file") from exc
    except Exception as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__   # torch's explanation follows
        raise CheckpointError(f"checkpoint {path} is damaged or not a torch checkpoint: {first}") from exc
    if not isinstance(state, dict):
        raise CheckpointError(f"checkpoint {path} is not a checkpoint of this project (a {type(state).__name__})")
    return state


def format_of(path: str | os.PathLike, aliases: dict[str, str] | None = None) -> str | None:
    """The format id of the checkpoint at `path` (renamed ids as their new names), or None where the
    file cannot be read or names none."""
    try:
        found = load_state(path).get("format")
    except CheckpointError:
        return None
    return (aliases or {}).get(found, found)


def read(path: str | os.PathLike, full: str, acting: str | None = None, accept_acting: bool = False,
         aliases: dict[str, str] | None = None, what: str = "") -> dict:
    """The state of a checkpoint of format `full` (and `acting` with `accept_acting`), its format
    renamed by `aliases` set to the new id. CheckpointError names the file and the reason: unreadable,
    another format, or acting weights where a full checkpoint is needed (`what`: what they hold)."""
    path = os.fspath(path)
    state = load_state(path)
    found = (aliases or {}).get(state.get("format"), state.get("format"))
    if found == acting and acting is not None and not accept_acting:
        raise CheckpointError(f"checkpoint {path} holds acting weights only{f' ({what})' if what else ''}: resume or "
                              "evaluate from the full checkpoint beside it (agent.pt)")
    if found != full and not (accept_acting and found == acting):
        raise CheckpointError(f"checkpoint {path} is not a {full} checkpoint (format {state.get('format')!r})")
    state["format"] = found
    return state


def differences(theirs: dict, cfg, fields: tuple[str, ...]) -> list[str]:
    """'field theirs (this agent: ours)' for each of `fields` where a checkpoint's config differs from `cfg`."""
    return [f"{k} {theirs[k]!r} (this agent: {getattr(cfg, k)!r})" for k in fields if theirs[k] != getattr(cfg, k)]


def load_all_or_none(modules: dict[str, nn.Module], state: dict) -> None:
    """Load state[name] into each module; if one does not fit (RuntimeError), every module gets its own
    weights back before the error goes on, so a failed hot reload leaves the agent as it was."""
    backup = {name: {k: v.clone() for k, v in m.state_dict().items()} for name, m in modules.items()}
    try:
        for name, module in modules.items():
            module.load_state_dict(state[name])
    except RuntimeError:
        for name, weights in backup.items():
            modules[name].load_state_dict(weights)
        raise
