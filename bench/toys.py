"""Per-seed values of every toy learning test, to set (and re-check) the pooled margins the tests hold.

A toy test (test/test_learning.py, test/test_dqn.py) pools a few seeds and holds their mean to a
margin. One seed's training path changes with the CPU's float kernels (AVX2 against AVX-512) and with
the threads, so a margin must sit well inside the spread over seeds. This runs each test's own function
(test/toy_runs.py) for `--seeds` seeds, two at a time, and prints every seed's value, the mean, the
standard deviation, the minimum, the margin the test holds and how many standard errors of the pooled
mean separate the two.

    .venv/bin/python bench/toys.py [--seeds 8] [--tests reach corridor track dqn_look quit inverse heldout] [--precision fp32]
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))

from sugarl_ros.core.config import PRECISIONS  # noqa: E402
import toy_runs  # noqa: E402

TESTS = toy_runs.TOYS


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--tests", nargs="+", default=list(TESTS), choices=list(TESTS))
    parser.add_argument("--precision", default="fp32", choices=list(PRECISIONS))
    args = parser.parse_args()
    cpu = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name")), platform.machine())
    avx512 = "avx512" in open("/proc/cpuinfo").read()
    print(f"{cpu}, {os.cpu_count()} cores, AVX-512 {'yes' if avx512 else 'no'}; precision {args.precision}; seeds 0..{args.seeds - 1}")
    for name in args.tests:
        toy = TESTS[name]
        function, value, what, margin, pooled = toy.run, toy.value, toy.what, toy.margin, len(toy.seeds)
        start = time.monotonic()
        runs = toy_runs.in_processes(function, [(seed, PRECISIONS[args.precision]) for seed in range(args.seeds)])
        values = np.array([value(r) for r in runs])
        sd = values.std(ddof=1) if len(values) > 1 else float("nan")
        separation = (values.mean() - margin) / (sd / np.sqrt(pooled)) if sd > 0 else float("inf")
        print(f"\n{name}: {what} per seed: {' '.join(f'{v:.3f}' for v in values)}")
        print(f"  mean {values.mean():.3f}, sd {sd:.3f}, min {values.min():.3f}; the test pools {pooled} seeds against "
              f"{margin}: {separation:.1f} standard errors apart ({time.monotonic() - start:.0f} s)")


if __name__ == "__main__":
    main()
