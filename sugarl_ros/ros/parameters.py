"""ROS parameters declared from a config dataclass: names, defaults and descriptions come from its
fields (`sugarl_ros.core.params`), never written a second time."""
from __future__ import annotations

from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from sugarl_ros.core.params import from_parameters, parameters


def declare_config(node: Node, cls: type, runtime: tuple[str, ...] = (), deprecated: dict[str, str] | None = None) -> Any:
    """Declare one parameter per flat field of `cls` (read-only unless named in `runtime`) and return the
    config of their values; ValueError names a bad one, and any given parameter the node does not have
    (a misspelt name in a params file would otherwise be dropped without a word). `deprecated` maps
    old names, still accepted with a warning, to their new names."""
    values = {}
    for p in parameters(cls):
        descriptor = ParameterDescriptor(description=p.description, read_only=p.name not in runtime, dynamic_typing=True)
        values[p.name] = node.declare_parameter(p.name, p.default, descriptor).value
    for old, new in (deprecated or {}).items():
        descriptor = ParameterDescriptor(description=f"deprecated: use {new}", read_only=True, dynamic_typing=True)
        value = node.declare_parameter(old, None, descriptor).value
        if value is not None:
            node.get_logger().warning(f"parameter {old} is deprecated and will be removed in the next release: use {new} "
                                      f"(its value {value!r} is used, also over any {new} given)")
            values[new] = value
    # rclpy keeps every override from the command line and params files (no public accessor)
    given = set(getattr(node, "_parameter_overrides", {}))
    unknown = sorted(given - set(values) - set(deprecated or {}) - {"use_sim_time"})
    if unknown:
        raise ValueError(f"unknown parameters {unknown} for node {node.get_name()}; it has: {sorted(values)}")
    return from_parameters(cls, values)
