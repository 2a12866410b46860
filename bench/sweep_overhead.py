"""What `sugarl-sweep` costs over running the same trials by hand, one per core, in one sitting.

The same trials (default: Boxing, the random view, seeds 0..N-1 with N = the cores, 50k agent steps: about 5
minutes each on one core) run twice into two fresh folders: by hand, as N `sugarl-atari train` processes
started together with one thread each, and as one `sugarl-sweep` (a local Ray of N CPUs, one trial per CPU),
its whole command timed, Ray's start and stop included. Printed: each side's wall seconds, the trials' own
training seconds (their eval.json), and the sweep's overhead as a share of the by-hand wall time (the
issue's target: <= 5%). Run it on an idle machine; it takes about twice one trial's time.

    .venv/bin/python bench/sweep_overhead.py [--steps 50000] [--method random] [--trials 2] [--out runs/bench_sweep]
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import measure  # bench/measure.py: cpu_name

ROOT = Path(__file__).resolve().parents[1]


def by_hand(trials: list[list[str]], env: dict) -> float:
    """Wall seconds of the trials' commands started together, until the last exits."""
    start = time.monotonic()
    procs = [subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT) for argv in trials]
    codes = [p.wait() for p in procs]
    if any(codes):
        raise SystemExit(f"a trial by hand failed: exit statuses {codes}")
    return time.monotonic() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=50_000)
    parser.add_argument("--method", default="random")
    parser.add_argument("--game", default="boxing")
    parser.add_argument("--trials", type=int, default=os.cpu_count(), help="trials (one per core)")
    parser.add_argument("--eval-episodes", type=int, default=3)
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "bench_sweep")
    args = parser.parse_args()
    for side in ("hand", "sweep"):
        shutil.rmtree(args.out / side, ignore_errors=True)
    seeds = [str(s) for s in range(args.trials)]
    common = ["--game", args.game, "--method", args.method, "--fovea", "30", "--steps", str(args.steps),
              "--eval-episodes", str(args.eval_episodes), "--quiet"]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    hand = [[sys.executable, "-m", "sim_bridge.backends.atari_runs", "train", *common, "--seed", s, "--threads", "1",
             "--out", str(args.out / "hand")] for s in seeds]
    print(f"{measure.cpu_name()}; {args.trials} trials of {args.game} {args.method}, {args.steps:,} steps each", flush=True)
    hand_s = by_hand(hand, env)
    print(f"by hand: {hand_s:.1f} s", flush=True)
    sweep = [sys.executable, "-m", "sugarl_ros.tools.sweep", "--suite", "atari", "--games", args.game, "--methods",
             args.method, "--fovea", "30", "--seeds", *seeds, "--steps", str(args.steps), "--eval-episodes",
             str(args.eval_episodes), "--num-cpus", str(args.trials), "--memory-per-trial", "1", "--storage",
             str(args.out / "sweep")]
    start = time.monotonic()
    done = subprocess.run(sweep, env=env, capture_output=True, text=True)
    sweep_s = time.monotonic() - start
    if done.returncode:
        raise SystemExit(f"the sweep failed ({done.returncode}):\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}")
    print(f"sugarl-sweep: {sweep_s:.1f} s (the whole command: Ray's start and stop included)")

    def trained(side: str) -> list[float]:
        return [json.loads(p.read_text())["train_wall_s"] for p in sorted((args.out / side).rglob("eval.json"))]
    print(f"the trials' own training seconds: by hand {', '.join(f'{t:.0f}' for t in trained('hand'))}; "
          f"in the sweep {', '.join(f'{t:.0f}' for t in trained('sweep'))}")
    print(f"overhead: {100 * (sweep_s - hand_s) / hand_s:+.1f}% of the by-hand wall time (target: <= 5%)")


if __name__ == "__main__":
    main()
