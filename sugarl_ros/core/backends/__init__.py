"""The simulator backends, chosen by one lookup: `backend(name)`.

- `robosuite`: a Robosuite task seen through a movable 5-DoF camera (`robosuite.py`);
- `atari`: an ale-py game seen through a foveal crop (`atari.py`).

A backend is its spec here (`spec.py`, the interface: settings, declared spaces, the sensory command's
wire format, evaluation ids) and its runtime in `sim_bridge/backends/` (the simulator the bridge
steps). Adding one is those two modules, an entry in BACKENDS and, for its parameters, a field of
BackendSettings; the bridge, the policy, the trainer and the tools never name a backend. Entries are
"module:Class" strings, imported when first looked up.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass, field

from sugarl_ros.core.backends.atari import AtariConfig
from sugarl_ros.core.backends.robosuite import EnvConfig

BACKENDS: dict[str, object] = {
    "robosuite": "sugarl_ros.core.backends.robosuite:RobosuiteSpec",
    "atari": "sugarl_ros.core.backends.atari:AtariSpec",
}


@dataclass(frozen=True)
class BackendSettings:
    """Every backend's settings; the bridge's, the policy's and the trainer's parameters flatten it under the
    same names, so one block of parameters feeds all three."""

    robosuite: EnvConfig = field(default_factory=EnvConfig, metadata={"prefix": ""})   # robosuite: task, robot, image, camera (no prefix)
    atari: AtariConfig = field(default_factory=AtariConfig, metadata={"prefix": "atari_"})   # atari: game, crop, grid (atari_*)


def _resolve(entry):
    if isinstance(entry, str):
        module, _, attr = entry.partition(":")
        entry = getattr(importlib.import_module(module), attr)
    return entry() if isinstance(entry, type) else entry


def backend(name: str):
    """The registered backend `name` (a BackendSpec); ValueError names an unknown one."""
    entry = BACKENDS.get(name)
    if entry is None:
        raise ValueError(f"parameter backend must be one of {sorted(BACKENDS)}, got {name!r}")
    if isinstance(entry, (str, type)):
        entry = BACKENDS[name] = _resolve(entry)
    return entry


def runtime(name: str) -> type:
    """The class of backend `name`'s simulator (its `runtime`, imported on first use)."""
    spec = backend(name)
    if isinstance(spec.runtime, str):
        module, _, attr = spec.runtime.partition(":")
        return getattr(importlib.import_module(module), attr)
    return spec.runtime


def suite(name: str):
    """The module of backend `name`'s grids of runs (its `suite`: a sweep's trials and their summary; atari's
    runs without ROS, `sugarl-atari`; robosuite's launch configs through `sugarl-experiment`); ValueError for
    a backend that has none."""
    spec = backend(name)
    if not spec.suite:
        raise ValueError(f"backend {name} has no suite of runs")
    return importlib.import_module(spec.suite)


def description(name: str, settings: BackendSettings) -> dict:
    """What a bag says made it (the bridge publishes it on sim/description, JSON): the backend and the flat
    parameters of its settings (`ingest.description_spaces` reads it back)."""
    from sugarl_ros.core.params import parameters, values

    field_name = backend(name).name
    own = {p.name for p in parameters(BackendSettings) if p.path[0] == field_name}
    return {"backend": name, "parameters": {k: v for k, v in values(settings).items() if k in own}}


def register(name: str, entry) -> None:
    """Add a backend (a BackendSpec, its class, or a "module:Class" string) under `name`."""
    BACKENDS[name] = entry
