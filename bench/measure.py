"""What the update benches measure alike (bench/update.py for SUGARL-DrQ, bench/dqn_update.py for SUGARL-DQN):
the device's peak, wall seconds with the device synchronised, per-phase seconds and FLOPs of an agent's
update, and the CPU's name."""
from __future__ import annotations

import collections
import os
import platform
import time

import torch
from torch.utils.flop_counter import FlopCounterMode


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def seconds(fn, device: torch.device = torch.device("cpu")) -> float:
    """Wall seconds of fn(), the device synchronised before and after."""
    sync(device)
    t0 = time.perf_counter()
    fn()
    sync(device)
    return time.perf_counter() - t0


def matmul_peak(dtype: torch.dtype, device: torch.device = torch.device("cpu"), n: int = 2048, repeats: int = 5) -> float:
    """GFLOP/s of the best of `repeats` n x n x n matmuls in `dtype` on the device (with torch's threads)."""
    a, b = torch.randn(n, n, device=device).to(dtype), torch.randn(n, n, device=device).to(dtype)
    a @ b
    best = min(seconds(lambda: a @ b, device) for _ in range(repeats))
    return 2 * n ** 3 / best / 1e9


def cpu_name() -> str:
    """The CPU's model name and whether it has AVX-512 (and AVX512-BF16)."""
    try:
        info = open("/proc/cpuinfo").read()
    except OSError:
        return platform.machine()
    model = next((line.split(":", 1)[1].strip() for line in info.splitlines() if line.startswith("model name")),
                 platform.machine())
    return f"{model}, {os.cpu_count()} cores, AVX-512 {'yes' if 'avx512f' in info else 'no'}, " \
           f"AVX512-BF16 {'yes' if 'avx512_bf16' in info else 'no'}"


class PhaseTimer:
    """Wraps an agent's phase methods ({phase: method name}): per update, each phase's own seconds (minus
    the phases it calls) and, while a FlopCounterMode is given, its own FLOPs."""

    def __init__(self, agent, phases: dict[str, str], counter: FlopCounterMode | None = None,
                 device: torch.device = torch.device("cpu")) -> None:
        self.seconds, self.flops = collections.defaultdict(list), collections.defaultdict(float)
        self.counter, self.device, self._calls = counter, device, []   # per open call: [seconds, flops] of the phases it called
        for phase, method in phases.items():
            setattr(agent, method, self._wrap(phase, getattr(agent, method)))

    def _wrap(self, phase: str, fn):
        def timed(*args, **kwargs):
            self._calls.append([0.0, 0.0])
            flops0 = self.counter.get_total_flops() if self.counter else 0
            sync(self.device)
            t0 = time.perf_counter()
            out = fn(*args, **kwargs)
            sync(self.device)
            elapsed = time.perf_counter() - t0
            flops = (self.counter.get_total_flops() - flops0) if self.counter else 0
            inner_seconds, inner_flops = self._calls.pop()
            self.seconds[phase].append(elapsed - inner_seconds)
            self.flops[phase] += flops - inner_flops
            if self._calls:
                self._calls[-1][0] += elapsed
                self._calls[-1][1] += flops
            return out
        return timed
