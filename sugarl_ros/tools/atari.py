"""`sugarl-atari`: the atari backend's runs without ROS (train, sweep, evaluate and summarise a grid of
SUGARL-DQN and SUGARL-SAC runs; `sugarl-atari --help`). The command lives with its backend (`backends.suite("atari")`); this is its
entry point, as it was before the backend had a module of its own."""
from __future__ import annotations

import sys

from sugarl_ros.core import backends


def main(argv: list[str] | None = None) -> int:
    return backends.suite("atari").main(argv)


if __name__ == "__main__":
    sys.exit(main())
