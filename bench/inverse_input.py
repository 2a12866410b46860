"""Which inverse-model input learns as well for less time? Side by side in one run, for
`inverse_input: own_encoder` (its own conv on frame pairs) and `shared_features` (an MLP on the
shared encoder's detached features): the sensory toy task of test/test_learning.py (the camera must
keep the object the motor action moves in view, trained on beta * r_sugarl alone) and the wall time.

    .venv/bin/python bench/inverse_input.py [--steps 2100] [--episodes 40]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))

from toy_tasks import TRACK, Track, run_episodes, train  # noqa: E402

from sugarl_ros.core.config import AgentConfig  # noqa: E402

def run(inverse: str, steps: int, episodes: int) -> tuple[float, float, float, float]:
    """(object in view with the learned camera, with a random camera, final inverse loss, seconds)."""
    start = time.perf_counter()
    agent, metrics = train(AgentConfig(**TRACK, inverse_input=inverse), Track(0), Track.window, steps, motor_policy="random")
    seconds = time.perf_counter() - start
    loss = metrics.get("inverse_loss", float("nan"))
    learned = run_episodes(agent, Track(2), episodes, explore=False, motor_policy="random")["in_view"]
    random = run_episodes(agent, Track(2), episodes, explore=False, motor_policy="random", sensory_policy="random")["in_view"]
    return learned, random, loss, seconds


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--steps", type=int, default=2100)
    p.add_argument("--episodes", type=int, default=40)
    args = p.parse_args()
    rows = {inverse: run(inverse, args.steps, args.episodes) for inverse in ("own_encoder", "shared_features")}
    print(f"\nTrack toy task, {args.steps} agent steps, object in view over {args.episodes} eval episodes")
    for inverse, (learned, random, loss, seconds) in rows.items():
        print(f"  {inverse:15s}: learned camera {learned:.2f} vs random camera {random:.2f}, "
              f"inverse loss {loss:.3f} (predicting the mean: 0.333), training {seconds:5.1f} s")


if __name__ == "__main__":
    main()
