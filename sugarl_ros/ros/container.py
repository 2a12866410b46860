"""Several nodes in one process (ROS 2 composition): `python -m sugarl_ros.ros.container`.

    python -m sugarl_ros.ros.container --node sim_bridge sim_bridge.node actor_0.sim_bridge.yaml \\
        --node pvm_node sugarl_ros.nodes.pvm_node actor_0.pvm_node.yaml --sim-time pvm_node \\
        --ros-args -r __ns:=/actor_0 -r /clock:=/actor_0/clock

Each `--node NAME MODULE PARAMS_FILE` builds the node class `MODULE.NODE` named NAME with its own
params file (and `use_sim_time` with `--sim-time NAME`); the arguments after `--ros-args` (namespace,
remaps) apply to every node. The nodes share one executor, so the messages between them are handed
over inside the process, without waking another one: `sugarl-launch` runs a config's nodes that name
the same `container` this way (bench/loop.py measures the difference). Same exit codes as one node.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from rclpy.node import Node

from sugarl_ros.ros.node_main import run_nodes


def node_class(module: str) -> type[Node]:
    """The node class a node module offers for composition (its `NODE`)."""
    cls = getattr(importlib.import_module(module), "NODE", None)
    if not (isinstance(cls, type) and issubclass(cls, Node)):
        raise SystemExit(f"module {module} has no NODE (the rclpy Node subclass to compose)")
    return cls


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args = argv[argv.index("--ros-args"):] if "--ros-args" in argv else []
    parser = argparse.ArgumentParser(prog="python -m sugarl_ros.ros.container", description=__doc__.split("\n")[0])
    parser.add_argument("--node", nargs=3, action="append", required=True, metavar=("NAME", "MODULE", "PARAMS_FILE"))
    parser.add_argument("--sim-time", action="append", default=[], metavar="NAME", help="this node uses /clock")
    args = parser.parse_args(argv[: len(argv) - len(ros_args)])
    names = [name for name, _, _ in args.node]
    if len(set(names)) != len(names) or not set(args.sim_time) <= set(names):
        parser.error(f"node names must be distinct and --sim-time must name one of them: {names}, {args.sim_time}")

    def maker(name: str, module: str, params_file: str):
        cls = node_class(module)
        local = ["--ros-args", "-r", f"__node:={name}", "--params-file", params_file]
        if name in args.sim_time:
            local += ["-p", "use_sim_time:=true"]
        return name, lambda: cls(cli_args=local)

    return run_nodes([maker(*spec) for spec in args.node], [sys.argv[0], *ros_args])


if __name__ == "__main__":
    sys.exit(main())
