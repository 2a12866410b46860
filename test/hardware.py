"""What this machine's CPU can run, for the tests of paths that need it."""
from __future__ import annotations

import functools
import os

import pytest


def cores_of_this_worker() -> int:
    """The CPU cores one test process may use: all of them, or under `make test`'s pytest-xdist workers its
    share (at least one)."""
    return max(1, len(os.sched_getaffinity(0)) // int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")))


@functools.cache
def bf16_convolutions_run() -> bool:
    """The project's encoder runs in bf16 here, with and without autograd: natively (AMX, AVX512-BF16),
    emulated by oneDNN on AVX-512, or not at all (an AVX2-only CPU). The agent itself turns bf16 on only
    where it is native (`native_bf16`); these tests force it on to check the mixed-precision code."""
    from sugarl_ros.core.agents.networks import bf16_unsupported

    return not bf16_unsupported()


needs_bf16 = pytest.mark.skipif(not bf16_convolutions_run(),
                                reason="this CPU cannot run bf16 convolutions at all (oneDNN needs AVX-512 BW/VL/DQ or AVX-NE-CONVERT)")
