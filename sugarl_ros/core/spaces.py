"""What a backend declares to the agent side (pure): its action spaces and what an observation is.

An agent family builds its agent from a `Spaces` alone, so the family never names the backend it
learns on: the motor and sensory action spaces (continuous `Box` of a size in [-1, 1], or `Discrete`
options), the image channels and side, the task (or game) and action repeat that set beta, the
backend's name (a checkpoint keeps it, so an evaluation knows where to run it) and, for the 2D
backends, the foveal grid the sensory options move the crop on.

A size the backend's settings leave open is None (the robosuite motor action: its controller's; the
image side: the bridge's image, which a policy and a trainer take from the data) and is filled in from
the first observation or bag (`completed`).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from sugarl_ros.core.fovea import FoveaGrid


@dataclass(frozen=True)
class Box:
    """Continuous actions: `size` values in [-1, 1] (None: not known before the data)."""

    size: int | None

    def describe(self) -> str:
        return f"continuous ({self.size if self.size is not None else 'any'} values in [-1, 1])"


@dataclass(frozen=True)
class Discrete:
    """Discrete actions: one of `n` options (a motor command carries the index as its one value)."""

    n: int

    def describe(self) -> str:
        return f"discrete ({self.n} options)"


@dataclass(frozen=True)
class Spaces:
    """A backend's spaces as an agent family needs them (see the module docstring)."""

    backend: str                       # the backend's registry name
    motor: Box | Discrete              # the motor action (what motor/command carries)
    sensory: Box | Discrete            # the sensory action (a camera motion, or an option of the view)
    channels: int                      # image channels (3 rgb8, 1 mono8)
    size: int | None                   # side of the square image (None: from the data)
    task: str                          # the task or game: sets beta, and a checkpoint names it
    action_repeat: int = 1             # simulator control steps per agent step (beta scales with it)
    view: FoveaGrid | None = None      # 2D backends: where the crop may go and what each option does

    def completed(self, size: int | None = None, motor_size: int | None = None) -> "Spaces":
        """These spaces with the sizes they leave open filled in (from the first observation or bag)."""
        out = self
        if out.size is None and size is not None:
            out = dataclasses.replace(out, size=int(size))
        if isinstance(out.motor, Box) and out.motor.size is None and motor_size is not None:
            out = dataclasses.replace(out, motor=Box(int(motor_size)))
        return out

    @property
    def complete(self) -> bool:
        return self.size is not None and not (isinstance(self.motor, Box) and self.motor.size is None)

    def conflicts(self, other: "Spaces") -> list[str]:
        """'field: ours vs theirs' for every field both give (a size None is open) and that differs:
        a checkpoint trained for `other` cannot continue on these spaces."""
        out = []
        for f in dataclasses.fields(self):
            if f.name == "action_repeat":   # beta's scale: a checkpoint keeps its own
                continue
            mine, theirs = getattr(self, f.name), getattr(other, f.name)
            if f.name == "size" and None in (mine, theirs):
                continue
            if f.name == "motor" and isinstance(mine, Box) and isinstance(theirs, Box) and None in (mine.size, theirs.size):
                continue
            if f.name == "view" and mine is not None and theirs is not None and mine.matches(theirs):
                continue   # another start view: the same crops and options
            if mine != theirs:
                out.append(f"{f.name} {theirs} (given: {mine})")
        return out
