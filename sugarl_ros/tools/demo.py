"""`make demo`: collect -> train -> evaluate SUGARL on Lift with the CPU default config, then a report.

1. `sugarl-launch configs/demo.yaml`: one actor group (bridge, pvm, policy, recorder) collects in
   lockstep into bags, the trainer learns from each finished bag and announces checkpoints, the policy
   hot-reloads them, alternating on the paper's schedule, until the trainer's `max_updates`.
2. `sugarl-eval` on the last checkpoint: its learned camera against a random view and the fixed start
   view, from Robosuite's sideview and from a look-away view.
3. `<out>/report.md`: the learning curves, the evaluation table and chart, the gaze heat map and a
   strip of the agent's observations. Every number in it is read from the files the run wrote
   (`checkpoints/metrics/*.csv`, `eval/metrics.json`, the bags).

    .venv/bin/python -m sugarl_ros.tools.demo [--out runs/demo] [--quick]
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from PIL import Image as PILImage
from tqdm import tqdm

from sugarl_ros.core.bags import finished_bags
from sugarl_ros.core.ingest import read_episodes
from sugarl_ros.ros.graph import ros_domain
from sugarl_ros.tools.evaluate import evaluate

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "configs" / "demo.yaml"
# --quick: the same pipeline at toy sizes (a minute or two), for tests and a first look
QUICK = {"nodes.sim_bridge.parameters.horizon": 40, "nodes.sim_bridge.parameters.image_width": 32,
         "nodes.sim_bridge.parameters.image_height": 32, "nodes.trainer.parameters.max_updates": 20,
         "nodes.trainer.parameters.checkpoint_every": 10,
         **{f"nodes.{n}.parameters.{k}": v for n in ("policy_node", "trainer")
            for k, v in dict(learning_starts=40, batch_size=16, hidden_dim=32, std_steps=60).items()}}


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


def collect_and_train(out: Path, overrides: dict, timeout: float) -> float:
    """Run the launch until the trainer is done; returns its wall time. The launcher's output goes to
    <out>/launch.log, the trainer's progress to a bar."""
    sets = [f"runs_dir={out.parent}", f"name={out.name}"] + [f"{k}={v}" for k, v in overrides.items()]
    command = [sys.executable, "-m", "sugarl_ros.tools.launch", str(CONFIG), *[a for s in sets for a in ("--set", s)]]
    out.mkdir(parents=True, exist_ok=True)
    updates_csv = out / "checkpoints" / "metrics" / "updates.csv"
    total = int(overrides.get("nodes.trainer.parameters.max_updates", 1200))
    start = time.monotonic()
    with open(out / "launch.log", "w") as log, tqdm(total=total, desc="collect + train", unit="update") as bar:
        launch = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
        try:
            while launch.poll() is None:
                if time.monotonic() - start > timeout:
                    raise TimeoutError(f"collect + train did not finish within {timeout:.0f} s (see {out / 'launch.log'})")
                done = max(0, sum(1 for _ in open(updates_csv)) - 1) if updates_csv.exists() else 0
                bar.update(done - bar.n)
                time.sleep(1.0)
        finally:
            if launch.poll() is None:
                launch.send_signal(signal.SIGINT)
                launch.wait(timeout=60)
    if launch.returncode != 0:
        raise RuntimeError(f"the launch failed with exit code {launch.returncode}; see {out / 'launch.log'}")
    return time.monotonic() - start


def observation_strip(out: Path) -> tuple[Path, str]:
    """Every 4th observation of the last episode recorded to its end, as the camera saw it."""
    bags = [b for d in sorted((out / "bags").iterdir()) for b in finished_bags(d)]
    for bag in reversed(bags):
        complete = [e for e in read_episodes(bag).episodes if e[-1].terminated or e[-1].truncated]
        if complete:
            break
    episode = complete[-1]
    frames = [o.rgb for o in episode[::4]][:40]
    path = out / "observations.png"
    PILImage.fromarray(frame_strip(frames, columns=10, scale=2)).save(path)
    return path, f"{bag.name}, episode {episode[0].episode}, every 4th of its {len(episode)} observations"


def eval_chart(report: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = ("gripper_in_view_rate", "arm_visible_fraction", "object_in_view_rate", "success_rate")
    cameras = list(report["results"])
    views = list(next(iter(report["results"].values())))
    fig, axes = plt.subplots(1, len(views), figsize=(5 * len(views), 3.2), squeeze=False)
    for ax, view in zip(axes[0], views):
        for i, camera in enumerate(cameras):
            values = [report["results"][camera][view][k] for k in keys]
            ax.bar(np.arange(len(keys)) + 0.25 * (i - 1), values, 0.25, label=camera)
        ax.set_xticks(np.arange(len(keys)), [k.replace("_rate", "").replace("_", " ") for k in keys], fontsize=8)
        ax.set_ylim(0, 1.05)
        ax.set_title(f"start view: {view}")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _csv(path: Path) -> list[dict]:
    return list(csv.DictReader(open(path))) if path.exists() else []


def write_report(out: Path, overrides: dict, train_s: float, eval_s: float) -> Path:
    metrics = json.loads((out / "eval" / "metrics.json").read_text())
    updates = _csv(out / "checkpoints" / "metrics" / "updates.csv")
    episodes = _csv(out / "checkpoints" / "metrics" / "episodes.csv")
    state = json.loads((out / "checkpoints" / "trainer_state.json").read_text())
    strip, strip_caption = observation_strip(out)
    eval_chart(metrics, out / "eval" / "eval.png")
    window = max(1, len(updates) // 10)
    first = [float(r["inverse_loss"]) for r in updates[:window] if r["inverse_loss"]]
    last = [float(r["inverse_loss"]) for r in updates[-window:] if r["inverse_loss"]]
    lines = [f"# SUGARL on Lift: collect -> train -> evaluate ({out.name})", "",
             f"Config `configs/demo.yaml`{' with ' + ', '.join(f'`{k}={v}`' for k, v in overrides.items()) if overrides else ''}.",
             f"Collect + train: {train_s / 60:.1f} min wall; evaluation: {eval_s / 60:.1f} min.", "",
             "## Training", "",
             f"- {state['transitions']} agent steps collected in {len(episodes)} episodes, {state['updates']} updates "
             f"({state['updates'] / max(state['transitions'], 1):.2f} per agent step), "
             f"{sum(1 for r in state['bags'].values() if not r)} bags trained on, {sum(1 for r in state['bags'].values() if r)} skipped.",
             ]
    if first and last:
        lines.append(f"- inverse-model error (mean squared, per motor dimension): {np.mean(first):.3f} over the first {window} "
                     f"updates, {np.mean(last):.3f} over the last {window}.")
    if episodes:
        returns = [float(e["return"]) for e in episodes]
        k = max(1, len(returns) // 4)
        lines.append(f"- episode return while collecting: {np.mean(returns[:k]):.2f} (first {k} episodes) -> "
                     f"{np.mean(returns[-k:]):.2f} (last {k}).")
    lines += ["", "![learning curves](checkpoints/metrics/learning_curves.png)", "",
              f"## Evaluation ({metrics['episodes']} episodes per row, {metrics['horizon']} control steps each, "
              f"checkpoint after {metrics['updates']} updates)", "",
              "| camera | start view | mean return | success | gripper in view | arm visible | object in view |",
              "|---|---|---|---|---|---|---|"]
    for camera, views in metrics["results"].items():
        for view, m in views.items():
            lines.append(f"| {camera} | {view} | {m['mean_return']:.2f} | {m['success_rate']:.2f} | {m['gripper_in_view_rate']:.2f} "
                         f"| {m['arm_visible_fraction']:.2f} | {m['object_in_view_rate']:.2f} |")
    lines += ["", "Where the learned camera does not beat a baseline:", ""]
    worse = []
    for view in next(iter(metrics["results"].values())):
        learned = metrics["results"]["learned"][view]
        for baseline in ("random", "fixed"):
            other = metrics["results"][baseline][view]
            for key in ("mean_return", "gripper_in_view_rate", "object_in_view_rate"):
                if learned[key] <= other[key]:
                    worse.append(f"- {view}: {key} {learned[key]:.2f} (learned) vs {other[key]:.2f} ({baseline} view)")
    lines += worse or ["- nowhere: the learned camera beats both baselines on return and visibility from both start views."]
    saturation = float(np.mean([m["motor_abs_mean"] for views in metrics["results"].values() for m in views.values()]))
    if saturation > 0.8:
        lines += ["", f"The motor policy's mean actions are near saturation (mean |action| {saturation:.2f}): it pushes the "
                  "same way whatever it sees, so its camera matters little and a constant action is easy for the inverse "
                  "model to predict without looking. A longer run (configs/train.yaml) is what this needs."]
    lines += ["", "Visibility is judged from a segmentation render of the camera (a part counts as in view when it covers "
              f"at least {metrics['min_fraction'] * 100:.2f}% of the image).", "",
              "![evaluation](eval/eval.png)", "", "![gaze](eval/gaze.png)", "",
              f"## What the agent saw ({strip_caption})", "", f"![observations]({strip.name})", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=Path("runs/demo"), help="run directory (its parent is the runs dir)")
    parser.add_argument("--quick", action="store_true", help="toy sizes: the whole pipeline in a minute or two")
    parser.add_argument("--eval-episodes", type=int, default=3, help="evaluation episodes per camera and start view")
    parser.add_argument("--timeout", type=float, default=3600, help="seconds collect + train may take")
    args = parser.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    out = args.out.resolve()
    overrides = dict(QUICK) if args.quick else {}
    with ros_domain():   # the caller's ROS_DOMAIN_ID, else one no other process on this machine uses
        train_s = collect_and_train(out, overrides, args.timeout)
    start = time.monotonic()
    horizon = int(overrides.get("nodes.sim_bridge.parameters.horizon", 200))
    evaluate(str(out / "checkpoints" / "agent.pt"), out / "eval", 1 if args.quick else args.eval_episodes, horizon,
             seed=1000, look_away_deg=60.0, min_fraction=0.0015)
    report = write_report(out, overrides, train_s, time.monotonic() - start)
    print(f"wrote {report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
