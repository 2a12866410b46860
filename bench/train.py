"""The whole iteration with learning on at the paper's sizes, and the projected wall time of
configs/paper_lift.yaml on this machine, precision modes side by side in one run.

configs/paper_lift.yaml (84x84, PVM stack of 3, batch 256, hidden 1024, one update per 2 agent steps)
through the launcher, nodes and bags, with the learner on this CPU (`device: cpu`) and collection and
training alternating as they must on 2 cores (`max_due_updates: 0`: the policy waits while the
trainer owes updates, so the paper's ratio holds). For each precision mode (`bf16`, `bf16_scope`;
before: bf16 convs, the default until the all_but_outputs scope existed) it measures:
- the warm-up rate: agent steps/s before `learning_starts` (random actions, no updates);
- then for `--seconds`: agent steps/s and updates/s with learning on;
and projects paper_lift's wall time: its 8,000 warm-up steps at the warm-up rate plus the other
92,000 steps at the learning rate, and from the update rate (`projected_hours`). `--modes
overlapping` adds the other schedule (the actors collect while the trainer trains; on 2 cores they
starve it), `shipped` paper_lift.yaml's own (max_due_updates 100: overlapping while the trainer keeps
up); `--device cuda` puts the learner on a GPU (bench/gpu.sh).

    .venv/bin/python bench/train.py [--seconds 300] [--learning-starts 300] [--precisions "bf16 convs" ...]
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


from sugarl_ros.core.config import PRECISIONS
from sugarl_ros.ros.graph import ros_domain

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "paper_lift.yaml"


def agent_overrides(nodes: tuple[str, ...], **values) -> list[str]:
    return [a for n in nodes for k, v in values.items() for a in ("--set", f"nodes.{n}.parameters.{k}={v}")]


def paper_schedule() -> tuple[int, int, int]:
    """paper_lift.yaml's warm-up steps, total agent steps (learning_starts + update_every x max_updates)
    and agent steps per update."""
    from sugarl_ros.core.launch_config import load, parameters_of

    trainer = parameters_of(load(str(CONFIG), [])[1], "trainer")
    return (trainer["learning_starts"], trainer["learning_starts"] + trainer["update_every"] * trainer["max_updates"],
            trainer["update_every"])


SCHEDULES = {"alternating": 0, "overlapping": -1, "shipped": None}   # max_due_updates (shipped: paper_lift.yaml's)


def run(name: str, mode: str, precision: dict, seconds: float, learning_starts: int, runs: Path,
        device: str = "cpu") -> dict[str, float]:
    sets = ["--set", f"runs_dir={runs}", "--set", f"name={name}",
            "--set", f"nodes.trainer.parameters.device={device}", "--set", "nodes.trainer.parameters.watch_period=0.5"]
    if SCHEDULES[mode] is not None:
        sets += ["--set", f"nodes.policy_node.parameters.max_due_updates={SCHEDULES[mode]}"]
    sets += agent_overrides(("policy_node", "trainer"), learning_starts=learning_starts, **precision)
    launch = subprocess.Popen([sys.executable, "-m", "sugarl_ros.tools.launch", str(CONFIG), *sets],
                              stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, cwd=ROOT)
    policy_state = runs / name / "actor_0" / "policy_state.json"
    updates_csv = runs / name / "checkpoints" / "metrics" / "updates.csv"

    def counters() -> tuple[float, int, int]:
        try:
            steps = json.loads(policy_state.read_text())["agent_step"]
        except (OSError, ValueError, KeyError):
            steps = 0
        rows = list(csv.DictReader(open(updates_csv))) if updates_csv.exists() else []
        return time.monotonic(), steps, len(rows)

    def wait_for(condition, what: str) -> tuple[float, int, int]:
        end = time.monotonic() + 900
        while True:
            now = counters()
            if condition(now):
                return now
            if time.monotonic() > end or launch.poll() is not None:
                raise RuntimeError(f"{name}: {what} not reached within 900 s (launch exit {launch.poll()})")
            time.sleep(0.25)

    try:
        w0 = wait_for(lambda c: c[1] >= 20, "agent step 20")                       # the graph is up and stepping
        w1 = wait_for(lambda c: c[1] >= learning_starts - 20, "the end of the warm-up")
        t0 = wait_for(lambda c: c[2] >= 5, "5 updates")                             # learning is on
        time.sleep(seconds)
        t1 = counters()
    finally:
        launch.send_signal(signal.SIGINT)
        launch.wait(timeout=90)
    steps, updates = (t1[1] - t0[1]) / (t1[0] - t0[0]), (t1[2] - t0[2]) / (t1[0] - t0[0])
    return {"warmup_steps_per_s": (w1[1] - w0[1]) / (w1[0] - w0[0]), "steps_per_s": steps, "updates_per_s": updates,
            "updates_per_step": updates / max(steps, 1e-9)}


def projected_hours(r: dict[str, float], warmup: int, total: int, update_every: int) -> tuple[float, float]:
    """paper_lift's wall time: the warm-up at its rate, then the rest (a) at the measured agent steps/s,
    (b) as the paper's ratio makes it once the backlog of due updates at the end of the warm-up is paid
    (the window's updates per agent step show how much of it the window caught): each agent step
    collected at the warm-up rate plus 1/update_every of an update at the measured update rate, as when
    collection and training alternate."""
    rest = total - warmup
    measured = warmup / r["warmup_steps_per_s"] + rest / r["steps_per_s"]
    steady = warmup / r["warmup_steps_per_s"] + rest * (1 / r["warmup_steps_per_s"] + 1 / (update_every * r["updates_per_s"]))
    return measured / 3600, steady / 3600


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=300.0,
                        help="measured seconds with learning on, per run: alternating on a CPU needs a few cycles of an "
                             "episode's bag, then the updates it makes due (~150 s each at batch 256)")
    parser.add_argument("--learning-starts", type=int, default=300, help="warm-up steps of each run (paper: 8,000)")
    parser.add_argument("--precisions", nargs="+", default=list(PRECISIONS), choices=list(PRECISIONS),
                        help="precision modes (those this device does not compute natively are skipped, and said)")
    parser.add_argument("--modes", nargs="+", default=["alternating"], choices=list(SCHEDULES),
                        help="alternating (max_due_updates 0), overlapping (-1), shipped (paper_lift.yaml's 100)")
    parser.add_argument("--device", default="cpu", help="the trainer's device: cpu | cuda (bench/gpu.sh)")
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    warmup, total, update_every = paper_schedule()
    import torch

    from sugarl_ros.core.agents.networks import native_bf16

    if not native_bf16(torch.device(args.device)):   # the trainer would run these in fp32: they would time fp32 again
        for precision in [p for p in args.precisions if PRECISIONS[p]["bf16"]]:
            print(f"skipped {precision}: {args.device} does not compute bf16 natively (AMX, AVX512-BF16 or CUDA), so the "
                  "trainer runs it in fp32: the fp32 row is what it would measure")
            args.precisions.remove(precision)
    results = {}
    with ros_domain(), tempfile.TemporaryDirectory() as tmp:
        for mode in args.modes:
            for precision in args.precisions:
                name = f"{mode}-{precision.replace(' ', '-')}"
                results[mode, precision] = run(name, mode, PRECISIONS[precision], args.seconds, args.learning_starts, Path(tmp),
                                               args.device)
    print(f"configs/paper_lift.yaml, learner on {args.device} ({os.cpu_count()} CPU cores; 84x84, batch 256, hidden 1024, "
          f"one update per 2 agent steps), {args.seconds:.0f} s with learning on per run")
    for (mode, precision), r in results.items():
        if not r["steps_per_s"]:
            raise SystemExit(f"{mode} {precision}: no agent step in {args.seconds:.0f} s with learning on (the policy "
                             "waited for the trainer throughout): measure longer (--seconds)")
        measured, steady = projected_hours(r, warmup, total, update_every)
        print(f"  {mode:12s} {precision:22s} warm-up {r['warmup_steps_per_s']:5.1f} steps/s; learning: "
              f"{r['steps_per_s']:5.2f} agent steps/s, {r['updates_per_s']:5.2f} updates/s "
              f"({r['updates_per_step']:4.2f} per agent step); paper_lift ({total:,} steps) projected {measured:4.1f} h "
              f"from the agent steps/s, {steady:4.1f} h from the update rate")


if __name__ == "__main__":
    main()
