"""The trainer's allocator policy (`retain_memory`): an update reuses the memory the last one freed."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

LAST_UPDATE_FAULTS = """
import resource, sys
import numpy as np
from sugarl_ros.core.memory import retain_freed_memory
if sys.argv[1] == "retain":
    assert retain_freed_memory(), "glibc's mallopt refused"
from sugarl_ros.core.agents.drq import SugarlAgent
from sugarl_ros.core.config import AgentConfig
from sugarl_ros.core.replay import ReplayBuffer

cfg = AgentConfig(batch_size=192, hidden_dim=256, bf16=False)   # conv activations of 41 MB: above glibc's 32 MB mmap limit
rng = np.random.default_rng(0)
replay = ReplayBuffer.for_agent(cfg, (84, 84), motor_dim=7, seed=0)
replay.add_first(rng.integers(0, 256, (84, 84, 3), dtype=np.uint8))
for t in range(60):
    replay.add_step(rng.uniform(-1, 1, 7), rng.uniform(-1, 1, 5), 0.0, rng.integers(0, 256, (84, 84, 3), dtype=np.uint8),
                    False, t == 59)
agent = SugarlAgent(7, 84, cfg)
faults = lambda: resource.getrusage(resource.RUSAGE_SELF).ru_minflt
counts = []
for _ in range(8):
    batch = replay.sample()
    before = faults()
    agent.update(batch)
    counts.append(faults() - before)
print(min(counts[3:]))   # the steady state: the fewest faults of updates 4..8
"""


def steady_page_faults_per_update(mode: str) -> int:
    out = subprocess.run([sys.executable, "-c", LAST_UPDATE_FAULTS, mode], capture_output=True, text=True, check=True)
    return int(out.stdout.strip())


@pytest.mark.skipif(any(k.startswith("MALLOC_") for k in os.environ) or "LD_PRELOAD" in os.environ,
                    reason="the allocator is tuned or replaced in this environment: its defaults are not what is compared")
@pytest.mark.slow
def test_an_update_reuses_the_memory_the_last_one_freed():
    """With glibc's defaults every update's large activations are fresh mmaps, each page faulted in (and
    zeroed by the kernel) again; with retain_freed_memory a later update finds them in the heap."""
    if sys.platform != "linux":
        pytest.skip("glibc's mallopt: Linux only")
    default, retained = steady_page_faults_per_update("default"), steady_page_faults_per_update("retain")
    print(f"minor page faults of an update after the third (batch 192, 84x84, fewest of 5): default {default}, "
          f"retained {retained}")
    assert default > 5000, f"the default allocator faulted only {default} pages: this comparison shows nothing here"
    assert retained < default / 20, f"with retained memory the update still faulted {retained} pages (default {default})"
