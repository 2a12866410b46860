"""The simulators behind the bridge, one per backend (the runtime half of `sugarl_ros.core.backends`).

`make(name, settings, seed)` builds backend `name`'s simulator from its settings; `BridgeCore` steps
any `Backend` (base.py, the interface) without naming one.
"""
from __future__ import annotations

from sugarl_ros.core import backends


def make(name: str, settings, seed: int = 0):
    """The simulator of backend `name` built from a BackendSettings (its own field) and the first seed."""
    spec = backends.backend(name)
    return backends.runtime(name).make(spec.settings(settings), seed)
