"""The benches run on any CPU: a precision mode the device cannot compute is skipped and said, not a crash."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow


def test_the_update_bench_skips_and_names_the_bf16_modes_where_the_cpu_cannot_compute_bf16():
    """As on a 2-core EPYC with AVX2 only (`SUGARL_NO_BF16=1` makes any machine one): it stopped there with
    oneDNN's 'bf16 path needs the cpu support ...' before; now every part runs in fp32."""
    done = subprocess.run([sys.executable, "bench/update.py", "--quick"], cwd=ROOT, capture_output=True, text=True,
                          timeout=900, env=dict(os.environ, SUGARL_NO_BF16="1"))
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "skipped bf16 convs: this device cannot compute bf16 convolutions (SUGARL_NO_BF16 is set)" in done.stdout
    assert "skipped bf16 all_but_outputs" in done.stdout and "fp32" in done.stdout and "s/update" in done.stdout


def test_the_learner_bench_of_bench_gpu_sh_runs_on_a_bare_python_without_ros_simulators_or_plotting(tmp_path):
    """bench/gpu.sh's figures come from bench/learner.py, run with the tree on PYTHONPATH: here with every
    package a bare GPU machine lacks made unimportable, on the CPU at smoke sizes."""
    missing = ("rclpy", "robosuite", "mujoco", "ale_py", "cv2", "matplotlib", "tensorboard", "PIL", "rosbags", "gymnasium",
               "rliable", "tqdm")
    code = f"""
import runpy, sys
for name in {missing!r}:   # as if not installed: import raises ModuleNotFoundError, find_spec gives None
    sys.modules[name] = None
sys.argv = ["bench/learner.py", "--device", "cpu", "--quick"]
runpy.run_path("bench/learner.py", run_name="__main__")
"""
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=900,
                          env=dict(os.environ, SUGARL_NO_BF16="1"))
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "SUGARL-DrQ (drq)" in done.stdout and "SUGARL-DQN (dqn)" in done.stdout and "updates/s" in done.stdout
