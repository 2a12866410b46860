"""`sugarl-atari`: the atari backend's runs without ROS (train, evaluate and summarise SUGARL-DQN and SUGARL-SAC
runs; `sugarl-atari --help`), and `sugarl-atari sweep`, the alias of `sugarl-sweep --suite atari`. The command
lives with its backend (`backends.suite("atari")`); this is its entry point."""
from __future__ import annotations

import sys

from sugarl_ros.core import backends


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["sweep"]:   # the alias of `sugarl-sweep --suite atari`
        from sugarl_ros.tools import sweep
        return sweep.main(["--suite", "atari", *argv[1:]])
    return backends.suite("atari").main(argv)


if __name__ == "__main__":
    sys.exit(main())
