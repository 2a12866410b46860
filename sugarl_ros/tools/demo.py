"""`make demo`: one short Lift episode through the ROS graph with a random camera and motor policy.

Starts sim_bridge in its own process, answers every observation with a random
motor action and a random camera Twist, and writes what the camera saw as a
PNG strip plus a short report. (Later: the full collect -> train -> evaluate job.)
"""
from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
from PIL import Image as PILImage
from tqdm import tqdm

from sim_bridge.env import EnvConfig
from sugarl_ros.ros.graph import bridge_and_client
from sugarl_ros.ros.ros_io import sensory_action_twist


def frame_strip(frames: list[np.ndarray], columns: int = 10, scale: int = 2) -> np.ndarray:
    """Tile frames row-major into one image, `columns` per row, each upscaled `scale` times (1 px gaps)."""
    h, w, _ = frames[0].shape
    rows = math.ceil(len(frames) / columns)
    sh, sw = h * scale, w * scale
    canvas = np.full((rows * (sh + 1) - 1, columns * (sw + 1) - 1, 3), 255, np.uint8)
    for i, frame in enumerate(frames):
        r, c = divmod(i, columns)
        big = frame.repeat(scale, axis=0).repeat(scale, axis=1)
        canvas[r * (sh + 1): r * (sh + 1) + sh, c * (sw + 1): c * (sw + 1) + sw] = big
    return canvas


def run(out: Path, steps: int, seed: int) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    params = {"seed": seed, "horizon": 2 * steps, "auto_reset": False}
    env = EnvConfig()  # the bridge's defaults: step duration and camera limits of the Twist conversion
    frames, rewards = [], []
    with bridge_and_client(params) as client:
        stamp = client.wait_for_bridge(timeout=120)
        frames.append(client.rgb(stamp))
        start = None
        for _ in tqdm(range(steps), desc="demo episode", unit="step"):
            motor = rng.uniform(-1, 1, 7)
            twist = sensory_action_twist(rng.uniform(-1, 1, 5), env.step_duration, env.camera)
            stamp = client.step(stamp, motor, twist, timeout=120)
            frames.append(client.rgb(stamp))
            rewards.append(client.info(stamp).reward)
            start = start or time.monotonic()  # the bridge's first step includes robosuite's numba JIT
        elapsed = time.monotonic() - start
        last = client.info(stamp)
    PILImage.fromarray(frame_strip(frames)).save(out / "camera_strip.png")
    report = {"steps": steps, "return": float(np.sum(rewards)), "truncated": bool(last.truncated),
              "steps_per_s": (steps - 1) / elapsed if steps > 1 else float("nan"), "strip": str(out / "camera_strip.png")}
    (out / "report.md").write_text(
        "# sugarl_ros demo: random policy, one Lift episode through ROS\n\n"
        f"- agent steps: {steps} (episode truncated at the horizon: {report['truncated']})\n"
        f"- env return: {report['return']:.4f}\n"
        f"- lockstep rate through the ROS graph (after the first step): {report['steps_per_s']:.1f} steps/s\n"
        f"- what the camera saw: ![strip](camera_strip.png)\n")
    return report


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", type=Path, default=Path("demo_output"))
    p.add_argument("--steps", type=int, default=40)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    report = run(args.out, args.steps, args.seed)
    print(f"wrote {report['strip']} and {args.out / 'report.md'}: {report['steps']} steps at "
          f"{report['steps_per_s']:.1f} steps/s, return {report['return']:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
