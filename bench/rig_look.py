"""Does a `configs/look.yaml` checkpoint turn a pan-tilt camera toward a moving object, on a rig it never saw?
A report, not a test (issue 33): `configs/deploy.yaml` drives test/pan_tilt_rig.py (a head on a tripod, 640x480
bgr8 at 30 Hz, a red ball sweeping in front of it like a gripper) for `--seconds`, armed, for each policy:

- learned: the checkpoint, greedy (deploy mode);
- untrained: a network of the checkpoint's size and config with fresh weights, greedy;
- random: that untrained network with deploy_noise 1.0 (its actions drawn about its mean, clipped: a camera
  that turns at random).

Printed per policy, in the rig's own terms: the ball's median pixel distance from the image centre over the
rig's frames, and the share of frames that show the ball. The look checkpoint was trained in Robosuite's Lift
scene to keep the arm in view; the rig's scene (a checker and a ball) is not one it saw, so this measures how
far the learned camera's behaviour carries, not the diagnostic's goal.

    sugarl-launch configs/look.yaml      # one seed, about 7 min: runs/look/checkpoints/agent.pt
    .venv/bin/python bench/rig_look.py --checkpoint runs/look/checkpoints/agent.pt [--seconds 30]
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "test"))   # the rig and the launch helper are the tests' fixtures

import measure  # noqa: E402  (bench/measure.py)


def untrained_like(checkpoint: Path, out: Path) -> Path:
    """A checkpoint of the same family, size and config as `checkpoint`, with fresh weights."""
    from sugarl_ros.core import agents

    family = agents.family_of_checkpoint(checkpoint)
    agent = family.load(checkpoint, "cpu")
    fresh = family.build(agent.cfg, family.spaces_of(agent), "cpu", seed=12345)
    fresh.save(out)
    return out


def drive(checkpoint: Path, seconds: float, runs: Path, name: str, noise: float = 0.0) -> dict:
    """The deploy launch against a fresh rig, armed, for `seconds`: the ball's centre distances of those frames."""
    from launch_run import Launch
    from pan_tilt_rig import PanTiltRig
    from rclpy.node import Node
    from std_srvs.srv import SetBool

    from sugarl_ros.ros.graph import ros_domain, spinning_context

    with ros_domain() as domain, spinning_context(domain) as ros:
        rig = ros.add(PanTiltRig(ros.context))
        node = ros.add(Node("operator", context=ros.context))
        enable = node.create_client(SetBool, "/actor_0/enable")
        sets = [f"checkpoint={checkpoint}", "image_topic=/rig/image_raw", "nodes.camera_adapter.parameters.pose_source=joints",
                "nodes.camera_adapter.parameters.joint_state_topic=/rig/joint_states",
                "nodes.command_output.parameters.joint_state_topic=/rig/joint_states",
                f"nodes.policy_node.parameters.deploy_noise={noise}"]
        with Launch(runs, *sets, config=ROOT / "configs" / "deploy.yaml", name=name) as run:
            if not enable.wait_for_service(timeout_sec=120):
                raise RuntimeError(f"the deploy launch did not start:\n{run.output()[-3000:]}")
            future = enable.call_async(SetBool.Request(data=True))
            end = time.monotonic() + 10
            while not future.done() and time.monotonic() < end:
                time.sleep(0.05)
            time.sleep(2.0)   # the first sets and the head's first moves
            rig.centre_distance.clear()
            rig.on_screen.clear()
            joints = []
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                joints.append(rig.joints.copy())
                time.sleep(0.1)
            distances, shown = np.array(rig.centre_distance), np.array(rig.on_screen)
    joints = np.array(joints)
    return {"frames": int(len(distances)), "median_px": float(np.median(distances)), "ball_shown": float(shown.mean()),
            "pan_mean": float(joints[:, 0].mean()), "tilt_mean": float(joints[:, 1].mean()),
            "pan_range": float(np.ptp(joints[:, 0])), "tilt_range": float(np.ptp(joints[:, 1]))}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", required=True, type=Path)
    p.add_argument("--seconds", type=float, default=30.0)
    p.add_argument("--out", type=Path, default=ROOT / "runs" / "bench_rig_look")
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    print(f"[rig_look] {args.checkpoint}, {args.seconds:g} s a policy; CPU: {measure.cpu_name()}")
    with tempfile.TemporaryDirectory() as tmp:
        fresh = untrained_like(args.checkpoint, Path(tmp) / "untrained.pt")
        results = {}
        for name, checkpoint, noise in (("learned", args.checkpoint, 0.0), ("untrained", fresh, 0.0), ("random", fresh, 1.0)):
            results[name] = drive(checkpoint.resolve(), args.seconds, args.out, name, noise)
            r = results[name]
            print(f"  {name}: the ball {r['median_px']:.0f} px from the centre (median over {r['frames']} frames), in the "
                  f"image on {r['ball_shown']:.2f} of them; pan {r['pan_mean']:+.2f} rad on average (range {r['pan_range']:.2f}), "
                  f"tilt {r['tilt_mean']:+.2f} (range {r['tilt_range']:.2f})", flush=True)
    print("\n| policy | ball's distance from the image centre, median (px) | frames with the ball in the image | "
          "mean pan, tilt (rad) |")
    print("|---|---|---|---|")
    for name, r in results.items():
        print(f"| {name} | {r['median_px']:.0f} | {r['ball_shown']:.2f} | {r['pan_mean']:+.2f}, {r['tilt_mean']:+.2f} |")
    (args.out / "results.json").write_text(json.dumps({"checkpoint": str(args.checkpoint), "seconds": args.seconds,
                                                       "cpu": measure.cpu_name(), "results": results}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
