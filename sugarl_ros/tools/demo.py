"""`make demo`: does the camera learn to look, and SUGARL on Lift, each collect -> train -> evaluate, then a report.

1. Learning to look (`configs/look.yaml`, one seed): the arm moves at random, the env reward is off,
   the camera starts up to 60 deg from sideview and learns from the held-out r_sugarl alone.
2. Joint SUGARL on Lift (`configs/demo.yaml`): motor and camera policies learn together on the env
   reward plus beta * r_sugarl, sized for 2 CPU cores.

Each part is `sugarl-launch CONFIG` (one actor group collecting in lockstep into bags, the trainer
learning from each finished bag and publishing acting weights, the policy hot-reloading them,
alternating) until the trainer's `max_updates`, then `sugarl-eval` on the last checkpoint: the learned
camera against a random view, the fixed start view and a raster sweep, from Robosuite's sideview and
from a look-away view. `<out>/report.md` has, per part, the learning curves, the evaluation table
with IQM and 95% CIs, the gaze heat maps and the agent's observations early and late in training.
Every number in it is read from the files the runs wrote (`*/checkpoints/metrics/*.csv`,
`*/eval/metrics.json`, the bags), and where a baseline wins, it says so.

A rerun is a fresh demo: the previous one in `<out>` is kept as `<out>.1` (then `.2`, ...); `--resume`
continues the runs there instead (a finished trainer then trains no more). The console and the
report's first lines say which.

    .venv/bin/python -m sugarl_ros.tools.demo [--out runs/demo] [--quick] [--only look|lift] [--resume]
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
from PIL import Image as PILImage

from sugarl_ros.core.bags import finished_bags
from sugarl_ros.core.ingest import read_episodes
from sugarl_ros.ros.graph import ros_domain
from sugarl_ros.core.camera import gaze_point
from sugarl_ros.core.plots import frame_strip, gaze_panels, pyplot
from sugarl_ros.tools import evaluate
from sugarl_ros.core.launch_config import max_updates_of
from sugarl_ros.tools.experiment import collect_and_train
from sugarl_ros.core.runs import RunInUse, start_or_resume
from sugarl_ros.tools.results import TABLE_TOP_Z, baselines, iqm_cell, recorded_episodes

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = {"look": ROOT / "configs" / "look.yaml", "lift": ROOT / "configs" / "demo.yaml"}
TITLES = {"look": "Learning to look: random arm, env reward off, camera trained by the held-out r_sugarl alone",
          "lift": "Joint SUGARL on Lift: motor and camera policies learn together"}
# --quick: the same pipeline at toy sizes (a minute or two per part), for tests and a first look
QUICK = {"nodes.sim_bridge.parameters.horizon": 40, "nodes.sim_bridge.parameters.image_width": 32,
         "nodes.sim_bridge.parameters.image_height": 32, "nodes.trainer.parameters.max_updates": 20,
         "nodes.trainer.parameters.checkpoint_every": 10,
         **{f"nodes.{n}.parameters.{k}": v for n in ("policy_node", "trainer")
            for k, v in dict(learning_starts=40, batch_size=16, hidden_dim=32, std_steps=60).items()}}


def observation_strips(out: Path) -> list[tuple[Path, str]]:
    """Every 4th observation of the first and of the last episode recorded to its end, as the camera saw
    them: before the camera learned anything (the warm-up's random camera) and at the end of training."""
    bags = [b for d in sorted((out / "bags").iterdir()) for b in finished_bags(d)]
    strips = []
    for label, order in (("first", bags), ("last", list(reversed(bags)))):
        for bag in order:
            complete = [e for e in read_episodes(bag).episodes if e[-1].terminated or e[-1].truncated]
            if complete:
                break
        episode = complete[0] if label == "first" else complete[-1]
        path = out / f"observations_{label}.png"
        PILImage.fromarray(frame_strip([o.rgb for o in episode[::4]][:40], columns=10, scale=2)).save(path)
        strips.append((path, f"the {label} episode ({bag.name}, episode {episode[0].episode}): every 4th of its "
                             f"{len(episode)} observations"))
    return strips


def training_gaze(out: Path, count: int = 10) -> tuple[Path, str] | None:
    """Where the camera looked while it trained: the gaze points (optical axis on the table plane) of
    the first `count` episodes that began once learning had started (the camera acting on barely
    trained weights) and of the last `count`, as two heat maps in `<out>/gaze_training.png`."""
    updates = _csv(out / "checkpoints" / "metrics" / "updates.csv")
    start = int(float(updates[0]["agent_step"])) if updates else 0
    learned = [(n, ep) for n, ep, _ in recorded_episodes(out) if n - (len(ep) - 1) >= start]
    if len(learned) < 2:
        return None
    half = min(count, len(learned) // 2)
    panels = {}
    for label, chosen in (("first", learned[:half]), ("last", learned[-half:])):
        points = [g[:2] for _, ep in chosen for g in (gaze_point(o.pose, TABLE_TOP_Z) for o in ep) if g is not None]
        panels[f"{label} {half} episodes (agent steps {chosen[0][0] - len(chosen[0][1]) + 1}-{chosen[-1][0]})"] = points
    path = out / "gaze_training.png"
    gaze_panels(panels, path, "while training: where the optical axis met the table plane (log counts)")
    return path, (f"the first {half} episodes after learning started (agent step {start}) and the last {half} of "
                  f"the {len(learned)} recorded since")


def eval_chart(report: dict, path: Path) -> None:
    plt = pyplot()

    keys = ("arm_visible_fraction", "gripper_in_view_rate", "object_in_view_rate")
    cameras = list(report["results"])   # the views the evaluation ran, in its order
    views = list(next(iter(report["results"].values())))
    fig, axes = plt.subplots(1, len(views), figsize=(5 * len(views), 3.2), squeeze=False)
    width = 0.8 / len(cameras)
    for ax, view in zip(axes[0], views):
        for i, camera in enumerate(cameras):
            m = report["results"][camera][view]
            iqm = np.array([m["iqm"][k] for k in keys])
            ci = np.array([m["ci95"][k] for k in keys]).T
            x = np.arange(len(keys)) + width * (i - (len(cameras) - 1) / 2)
            ax.bar(x, iqm, width, yerr=np.abs(ci - iqm), capsize=2, label=camera)
        ax.set_xticks(np.arange(len(keys)), [k.replace("_rate", "").replace("_fraction", "").replace("_", " ") for k in keys],
                      fontsize=8)
        ax.set_ylim(0, 1.05)
        ax.set_title(f"start view: {view} (IQM, 95% CI)")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _csv(path: Path) -> list[dict]:
    return list(csv.DictReader(open(path))) if path.exists() else []


def _mean(rows: list[dict], key: str) -> float:
    values = [float(r[key]) for r in rows if r.get(key) not in ("", None)]
    return float(np.mean(values)) if values else float("nan")


def training_lines(out: Path) -> list[str]:
    updates = _csv(out / "checkpoints" / "metrics" / "updates.csv")
    episodes = _csv(out / "checkpoints" / "metrics" / "episodes.csv")
    state = json.loads((out / "checkpoints" / "trainer_state.json").read_text())
    lines = [f"- {state['transitions']} agent steps collected in {len(episodes)} episodes, {state['updates']} updates "
             f"({state['updates'] / max(state['transitions'], 1):.2f} per agent step), "
             f"{sum(1 for r in state['bags'].values() if not r)} bags trained on, {sum(1 for r in state['bags'].values() if r)} skipped."]
    window = max(1, len(updates) // 10)
    first, last = updates[:window], updates[-window:]
    if updates and updates[0].get("inverse_loss"):
        lines.append(f"- inverse-model error (mean squared, per motor dimension) over the first / last {window} updates: "
                     f"training {_mean(first, 'inverse_loss'):.3f} / {_mean(last, 'inverse_loss'):.3f}, held out "
                     f"{_mean(first, 'inverse_heldout_error'):.3f} / {_mean(last, 'inverse_heldout_error'):.3f}, "
                     f"the blind guess (mean action) {_mean(first, 'inverse_blind_error'):.3f} / {_mean(last, 'inverse_blind_error'):.3f}.")
        since = int(float(updates[-1].get("informative_since") or -1))
        lines.append(f"- the held-out error first fell below the blind guess at update {since}." if since >= 0 else
                     "- the held-out error never fell below the blind guess: the camera's reward carried no information "
                     "about the view in this run.")
        lines.append(f"- n-step returns in the TD target over the last {window} updates: r_env {_mean(last, 'nstep_r_env'):.3f}, "
                     f"beta r_sugarl {_mean(last, 'nstep_r_sugarl'):.3f}.")
    if episodes:
        returns = [float(e["return"]) for e in episodes]
        k = max(1, len(returns) // 4)
        lines.append(f"- episode return while collecting: {np.mean(returns[:k]):.2f} (first {k} episodes) -> "
                     f"{np.mean(returns[-k:]):.2f} (last {k}).")
    return lines


def evaluation_lines(metrics: dict, keys: tuple[str, ...]) -> list[str]:
    lines = [f"{metrics['episodes']} episodes per row and seed ({len(metrics['checkpoints'])} seed(s)), "
             f"{metrics['horizon']} control steps each, checkpoint after {metrics['updates']} updates. Values: "
             "IQM over the episodes [95% stratified-bootstrap CI] (rliable).", "",
             "| camera | start view | " + " | ".join(k.replace("_", " ") for k in keys) + " | mean return |",
             "|---|---|" + "---|" * (len(keys) + 1)]
    for camera in metrics["results"]:
        for view, m in metrics["results"][camera].items():
            cells = [iqm_cell(m, k) if k in m["iqm"] else f"{m[k]:.2f}" for k in keys]   # success_rate: a fraction, no CI
            lines.append(f"| {camera} | {view} | " + " | ".join(cells) + f" | {m['mean_return']:.2f} |")
    lines += ["", "Where the learned camera does not beat a baseline (its IQM not above the baseline's, or the CIs overlap):", ""]
    worse = []
    for view, learned in metrics["results"]["learned"].items():
        for baseline in baselines(metrics):
            other = metrics["results"][baseline][view]
            for key in (k for k in keys if k in learned["iqm"]):
                if learned["iqm"][key] <= other["iqm"][key]:
                    worse.append(f"- {view}: {key} {learned['iqm'][key]:.2f} (learned) vs {other['iqm'][key]:.2f} ({baseline}): "
                                 f"the {baseline} camera wins")
                elif learned["ci95"][key][0] <= other["ci95"][key][1]:
                    worse.append(f"- {view}: {key} {learned['iqm'][key]:.2f} (learned) vs {other['iqm'][key]:.2f} ({baseline}): "
                                 "higher, but the CIs overlap")
    return lines + (worse or ["- nowhere: the learned camera beats every baseline, with CIs apart, from both start views."])


def with_overrides(overrides: dict) -> str:
    """' with `k=v`, ...' for the report's config line ('' without overrides)."""
    return " with " + ", ".join(f"`{k}={v}`" for k, v in overrides.items()) if overrides else ""


def part_report(part: str, out: Path, overrides: dict, train_s: float, eval_s: float, resumed_at: int | None = None) -> list[str]:
    metrics = json.loads((out / "eval" / "metrics.json").read_text())
    eval_chart(metrics, out / "eval" / "eval.png")
    rel = out.name
    keys = ("arm_visible_fraction", "gripper_in_view_rate", "object_in_view_rate")
    lines = [f"## {TITLES[part]}", "",
             f"Config `configs/{CONFIGS[part].name}`{with_overrides(overrides)}. "
             f"Collect + train: {train_s / 60:.1f} min wall; evaluation: {eval_s / 60:.1f} min."
             + ("" if resumed_at is None else f" Resumed (--resume) at update {resumed_at}: the collect + train time is this "
                                              "invocation's only, the numbers below are the whole run's."),
             "", "### Training", "",
             *training_lines(out), "", f"![learning curves]({rel}/checkpoints/metrics/learning_curves.png)", "",
             "### Evaluation", "", *evaluation_lines(metrics, keys + (("success_rate",) if part == "lift" else ())), ""]
    if part == "lift":
        saturation = float(np.mean([m["motor_abs_mean"] for views in metrics["results"].values() for m in views.values()]))
        if saturation > 0.8:
            lines += [f"The motor policy's mean actions are near saturation (mean |action| {saturation:.2f}): it pushes the "
                      "same way whatever it sees, so its camera matters little. A longer run (configs/train.yaml) is what "
                      "this needs.", ""]
    lines += ["Visibility is judged from a segmentation render of the camera (a part counts as in view when it covers "
              f"at least {metrics['min_fraction'] * 100:.2f}% of the image).", "",
              f"![evaluation]({rel}/eval/eval.png)", "", f"![gaze]({rel}/eval/gaze.png)", "", "### What the camera saw", ""]
    before_after = training_gaze(out)
    if before_after is not None:
        lines += [f"Where it looked, before and after: {before_after[1]}.", "", f"![gaze while training]({rel}/{before_after[0].name})", ""]
    for path, caption in observation_strips(out):
        lines += [f"{caption[0].upper()}{caption[1:]}:", "", f"![observations]({rel}/{path.name})", ""]
    return lines


# make demo's own sizes (the report's config lines name them): the Lift part stops at half of
# configs/demo.yaml's 800 updates, which learn nothing of Lift either (docs/results.md (b) has the full runs
# against their baselines), so that both parts, setup included, fit 20 minutes on a 2-core machine
# without AVX-512 (22.7 min with 800: setup 3.0, look 10.4 + 1.4, Lift 6.5 + 1.1)
DEMO = {"lift": {"nodes.trainer.parameters.max_updates": 400}}


def updates_done(out: Path) -> int | None:
    """The updates the trainer of a run in `out` had made (its trainer_state.json); None if it has none."""
    try:
        return int(json.loads((out / "checkpoints" / "trainer_state.json").read_text())["updates"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def run_part(part: str, out: Path, quick: bool, episodes: int, timeout: float, resume: bool = False) -> list[str]:
    overrides = dict(QUICK) if quick else dict(DEMO.get(part, {}))
    resumed_at = updates_done(out) if resume else None
    with ros_domain():   # the caller's ROS_DOMAIN_ID, else one no other process on this machine uses
        train_s = collect_and_train(CONFIGS[part], out, overrides, timeout, max_updates_of(CONFIGS[part], overrides),
                                    resume=resume)
    start = time.monotonic()
    horizon = int(overrides.get("nodes.sim_bridge.parameters.horizon", 200))
    evaluate.run([out / "checkpoints" / "agent.pt"], out / "eval", episodes=1 if quick else episodes, horizon=horizon,
                 seed=1000, look_away_deg=60.0, min_fraction=0.0015, config=CONFIGS[part],
                 set=[f"{k}={v}" for k, v in overrides.items()])
    return part_report(part, out, overrides, train_s, time.monotonic() - start, resumed_at)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=Path("runs/demo"), help="demo directory (one folder per part)")
    parser.add_argument("--quick", action="store_true", help="toy sizes: the whole pipeline in a few minutes")
    parser.add_argument("--only", choices=tuple(CONFIGS), help="run one part")
    parser.add_argument("--eval-episodes", type=int, default=2, help="evaluation episodes per camera and start view")
    parser.add_argument("--timeout", type=float, default=3600, help="seconds one part's collect + train may take")
    parser.add_argument("--resume", action="store_true",
                        help="continue the demo in --out (default: a fresh one, the previous kept as <out>.1)")
    args = parser.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    out = args.out.resolve()
    try:
        said = start_or_resume(out, args.resume, "demo")
    except RunInUse as exc:
        print(f"demo: {exc}", file=sys.stderr)
        return 2
    print(said, flush=True)
    start = time.monotonic()
    lines = []
    for part in [args.only] if args.only else list(CONFIGS):
        lines += run_part(part, out / part, args.quick, args.eval_episodes, args.timeout, args.resume)
    header = [f"# sugarl_ros demo ({out.name}): does the camera learn to look?", "", f"{said[0].upper()}{said[1:]}.", "",
              f"Both parts ran on {os.cpu_count()} CPU cores in {(time.monotonic() - start) / 60:.1f} min (setup not included).", ""]
    report = out / "report.md"
    report.write_text("\n".join(header + lines))
    print(f"wrote {report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
