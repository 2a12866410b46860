"""The whole iteration with learning on (configs/train.yaml: collect -> bags -> trainer -> hot reload),
overlapping vs alternating, measured side by side in one run.

- overlapping: the actor group collects while the trainer trains (they share the 2 cores);
- alternating: the policy waits while the trainer owes updates (`max_due_updates: 0`), so collecting
  and training take turns and the paper's ratio of one update per `update_every` agent steps holds.

Each runs for `--seconds` after the warm-up (`learning_starts` agent steps); printed: agent steps/s,
updates/s and updates per agent step (the paper's schedule asks for 1 / update_every).

    .venv/bin/python bench/train.py [--seconds 90] [--batch 64] [--image 64]
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sugarl_ros.ros.graph import ros_domain

ROOT = Path(__file__).resolve().parents[1]


def agent_overrides(nodes: tuple[str, ...], **values) -> list[str]:
    return [a for n in nodes for k, v in values.items() for a in ("--set", f"nodes.{n}.parameters.{k}={v}")]


def run(mode: str, seconds: float, batch: int, image: int, runs: Path) -> dict[str, float]:
    learning_starts = 200
    sets = ["--set", f"runs_dir={runs}", "--set", f"name={mode}",
            "--set", "nodes.sim_bridge.parameters.horizon=100",
            "--set", f"nodes.sim_bridge.parameters.image_width={image}", "--set", f"nodes.sim_bridge.parameters.image_height={image}",
            "--set", "nodes.trainer.parameters.watch_period=0.5", "--set", "nodes.trainer.parameters.checkpoint_every=20",
            "--set", f"nodes.policy_node.parameters.max_due_updates={0 if mode == 'alternating' else -1}"]
    sets += agent_overrides(("policy_node", "trainer"), learning_starts=learning_starts, batch_size=batch, std_steps=5000)
    launch = subprocess.Popen([sys.executable, "-m", "sugarl_ros.tools.launch", str(ROOT / "configs" / "train.yaml"), *sets],
                              stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, cwd=ROOT)
    state = runs / mode / "checkpoints" / "trainer_state.json"
    updates_csv = runs / mode / "checkpoints" / "metrics" / "updates.csv"

    def counters() -> tuple[float, int, int]:
        steps = json.loads((runs / mode / "actor_0" / "policy_state.json").read_text())["agent_step"]
        rows = list(csv.DictReader(open(updates_csv))) if updates_csv.exists() else []
        return time.monotonic(), steps, len(rows)

    try:
        end = time.monotonic() + 600
        while not state.exists():      # the warm-up is collected and the first checkpoint written
            if time.monotonic() > end or launch.poll() is not None:
                raise RuntimeError(f"{mode}: no checkpoint within 600 s")
            time.sleep(0.5)
        t0, s0, u0 = counters()
        time.sleep(seconds)
        t1, s1, u1 = counters()
    finally:
        launch.send_signal(signal.SIGINT)
        launch.wait(timeout=60)
    steps, updates = (s1 - s0) / (t1 - t0), (u1 - u0) / (t1 - t0)
    return {"steps_per_s": steps, "updates_per_s": updates, "updates_per_step": updates / max(steps, 1e-9)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=90.0, help="measured seconds per mode")
    parser.add_argument("--batch", type=int, default=64, help="batch size of the updates")
    parser.add_argument("--image", type=int, default=64, help="image size (pixels, square)")
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    with ros_domain(), tempfile.TemporaryDirectory() as tmp:
        results = {mode: run(mode, args.seconds, args.batch, args.image, Path(tmp)) for mode in ("overlapping", "alternating")}
    print(f"whole iteration with learning on ({args.image}x{args.image}, batch {args.batch}, 1 actor group, "
          f"{args.seconds:.0f} s each; the paper's schedule: 0.50 updates per agent step)")
    for mode, r in results.items():
        print(f"  {mode:12s} {r['steps_per_s']:6.2f} agent steps/s  {r['updates_per_s']:5.2f} updates/s  "
              f"{r['updates_per_step']:5.2f} updates per agent step")


if __name__ == "__main__":
    main()
