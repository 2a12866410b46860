"""The command outputs of a pan-tilt head (one module each way), by the `output` parameter's name.

Each module names its message (`MESSAGE`), the topic it goes to by default (`TOPIC`, ros2_control's
conventions), whether the unit is velocity-driven (`velocity(cfg)`: its safe command is 0, else the held
position) and how a `core.pan_tilt.JointCommand` becomes a message (`message(command, cfg, stamp_ns)`).
"""
from __future__ import annotations

import importlib

OUTPUTS = ("twist", "float64_array", "joint_trajectory")   # module names


def output(name: str):
    """The module of output `name`; ValueError names the known ones."""
    if name not in OUTPUTS:
        raise ValueError(f"parameter output must be one of {sorted(OUTPUTS)}, got {name!r}")
    return importlib.import_module(f"{__name__}.{name}")
