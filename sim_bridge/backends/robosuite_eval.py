"""The robosuite backend's evaluation (what `sugarl-eval` runs for its checkpoints): how a trained agent acts
and where it looks, against scripted-view baselines.

For each camera policy — the checkpoint's own (`learned`), a `random` view, the `fixed` start view and
a `raster` sweep, all with the checkpoint's motor policy (mean actions, or its diagnostic random
one) — and each start view — Robosuite's `sideview` (the paper's) and `look_away` (turned
`--look-away-deg` from it, so that arm and object are out of view and learning to look can show) —
it runs N episodes in the env directly (episode k of every row has the same seed) and writes
`metrics.json`:

- `mean_return`: the mean env return of an episode; `success_rate`: episodes in which the task's
  success check held at some step;
- `gripper_in_view_rate`, `object_in_view_rate`: the fraction of steps in which at least
  `min_fraction` of the image shows the gripper (the task's objects). Visibility is judged from a
  segmentation render of the camera (MuJoCo geom ids per pixel), not from projecting one point: a
  projected grip site is hidden by its own fingers;
- `arm_visible_fraction`: the fraction of steps in which the arm (its links or gripper) is in view,
  which is what lets the inverse model predict the motor action.

and `gaze.png`: a heat map of where the optical axis met the table, per camera policy and start view.
The same go to TensorBoard, in `<out>/tensorboard/` (so `tensorboard --logdir runs/` shows a run's
training curves and its evaluations together), at the checkpoint's update as the step: every row's
IQMs, mean return and success rate as scalars (`eval/<view>/<camera>/<metric>`), the gaze map, and a
strip of what the learned camera saw in its first episode from each start view.

With several checkpoints (one per training seed) every row pools their episodes, keeps each seed's
own values under `seeds`, and gives the interquartile mean of the per-episode values over all seeds'
episodes with a stratified-bootstrap 95% CI (`iqm`, `ci95`; the `rliable` package).
"""
from __future__ import annotations

import dataclasses
import json
import math
import multiprocessing
import os
import sys
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from sim_bridge.env import ActiveCameraEnv, EnvConfig
from sugarl_ros.core.agents import family_of, family_of_checkpoint
from sugarl_ros.core.camera import gaze_point
from sugarl_ros.core.checkpoints import CheckpointError
from sugarl_ros.core.plots import frame_strip, gaze_panels
from sugarl_ros.core.pvm import PVMBuffer
from sugarl_ros.core.backends.robosuite import RobosuiteSpec
from sugarl_ros.core.scripted import camera_actions
from sugarl_ros.core.stats import iqm_ci

CAMERA_POLICIES = RobosuiteSpec.eval_views   # the checkpoint's own camera, then the scripted ones
VISIBILITY = ("arm_visible_fraction", "gripper_in_view_rate", "object_in_view_rate")
DEFINITIONS = {
    "mean_return": "mean env return of an episode",
    "success_rate": "fraction of episodes in which the task's success check held at some step",
    "gripper_in_view_rate": "fraction of steps in which at least min_fraction of the image shows the gripper (segmentation)",
    "arm_visible_fraction": "fraction of steps in which at least min_fraction of the image shows the arm (links or gripper)",
    "object_in_view_rate": "fraction of steps in which at least min_fraction of the image shows the task's objects",
    "motor_abs_mean": "mean |motor action| of the policy's means (near 1: saturated, the same push whatever it sees)",
}
START_VIEWS = ("sideview", "look_away")


def camera_of(config: Path | None, overrides: list[str] = ()) -> dict:
    """The sim_bridge's camera_* and render_* parameters in a launch config after its `--set` overrides
    (`launch.load`; {} without a config), so the evaluation's camera moves within the limits it was
    trained with (a pan-tilt camera stays put, a narrowed pitch range stays narrow). ValueError names
    the config and the bad parameter."""
    if config is None:
        return {}
    from sugarl_ros.core import params
    from sugarl_ros.core.launch_config import load, parameters_of

    try:
        bridge = parameters_of(load(str(config), list(overrides))[1], "sim_bridge") or {}
        built = params.from_parameters(EnvConfig, {k: v for k, v in bridge.items() if k.startswith(("camera_", "render_"))})
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{config}: cannot read the sim_bridge camera parameters: {exc}") from exc
    return {"camera": built.camera, "render": built.render}


def load(checkpoint: str):
    """The agent of a checkpoint of any family (CheckpointError names the file and the reason)."""
    return family_of_checkpoint(checkpoint).load(checkpoint, "cpu")


def run_episodes(agent, env: ActiveCameraEnv, camera: str, episodes: int, seed: int, min_fraction: float,
                 progress=None) -> tuple[dict, list[np.ndarray]]:
    """Episodes of one camera policy from the env's start view; returns the metrics and the gaze points."""
    family = family_of(agent)
    parts = env.part_geoms()
    rng = np.random.default_rng(seed + 99)
    table_z = float(env.robosuite_env.table_offset[2]) if hasattr(env.robosuite_env, "table_offset") else 0.8
    returns, successes, gripper, objects, arm, gaze, motor_abs, seen = [], [], [], [], [], [], [], []
    per_episode = {key: [] for key in VISIBILITY}
    for episode in range(episodes):
        first = len(arm)
        obs, info = env.reset(seed=seed + episode)
        agent.rng = np.random.default_rng(seed + episode)   # the diagnostic random arm: the same motion for every camera
        pvm = PVMBuffer(agent.cfg.frame_stack, agent.cfg.pvm_mode)
        total, success, step, done = 0.0, False, 0, False
        while not done:
            seg = env.segmentation()
            threshold = min_fraction * seg.size
            gripper.append(np.isin(seg, parts["gripper"]).sum() >= threshold)
            objects.append(np.isin(seg, parts["object"]).sum() >= threshold)
            arm.append(np.isin(seg, np.concatenate([parts["arm"], parts["gripper"]])).sum() >= threshold)
            point = gaze_point(obs["pose"], table_z)
            if point is not None:
                gaze.append(point[:2])
            if camera == "learned" and episode == 0 and step % 4 == 0 and len(seen) < 40:   # the observation strip
                seen.append(obs["rgb"])
            pvm.add(episode, obs["rgb"], obs["depth"], obs["pose"])
            motor, sensory = family.act(agent, pvm.observation(env.intrinsics), False, step)
            motor_abs.append(float(np.abs(motor).mean()))
            if camera != "learned":   # a baseline camera with the checkpoint's motor policy
                sensory = camera_actions(camera, np.array([step]), rng, len(sensory), np.float64)[0]
            obs, reward, terminated, truncated, info = env.step(np.concatenate([motor, sensory]))
            total += reward
            success |= info["success"]
            step += 1
            done = terminated or truncated
            if progress is not None:
                progress.update(1)
        returns.append(total)
        successes.append(success)
        for key, flags in zip(VISIBILITY, (arm, gripper, objects)):
            per_episode[key].append(float(np.mean(flags[first:])))
    metrics = {"mean_return": float(np.mean(returns)), "success_rate": float(np.mean(successes)),
               "gripper_in_view_rate": float(np.mean(gripper)), "arm_visible_fraction": float(np.mean(arm)),
               "object_in_view_rate": float(np.mean(objects)), "motor_abs_mean": float(np.mean(motor_abs)),
               "episodes": episodes, "steps": len(gripper),
               "returns": [float(r) for r in returns], "per_episode": per_episode, "seen": seen}
    return metrics, gaze


def to_tensorboard(folder: Path, report: dict, gaze_png: Path, strips: dict[str, np.ndarray]) -> Path | None:
    """The evaluation's scalars and images as TensorBoard events in `folder`, at the checkpoint's update;
    None (and a message) when they cannot be written: metrics.json and gaze.png stand without them."""
    from PIL import Image
    from torch.utils.tensorboard import SummaryWriter

    step = int(report["updates"])
    try:
        writer = SummaryWriter(str(folder))
        for camera, views in report["results"].items():
            for view, m in views.items():
                for key, value in m["iqm"].items():
                    writer.add_scalar(f"eval/{view}/{camera}/{key}_iqm", value, step)
                writer.add_scalar(f"eval/{view}/{camera}/mean_return", m["mean_return"], step)
                writer.add_scalar(f"eval/{view}/{camera}/success_rate", m["success_rate"], step)
        writer.add_image("eval/gaze_map", np.asarray(Image.open(gaze_png).convert("RGB")), step, dataformats="HWC")
        for view, strip in strips.items():
            writer.add_image(f"eval/{view}/learned_camera_observations", strip, step, dataformats="HWC")
        writer.close()
    except OSError as exc:
        print(f"sugarl-eval: cannot write TensorBoard events to {folder}: {exc}; metrics.json and gaze.png are written",
              file=sys.stderr)
        return None
    return folder


def gaze_map(gaze: dict[tuple[str, str], list[np.ndarray]], path: Path, table_xy=(0.0, 0.0)) -> None:
    """One panel per (camera policy, start view): a row per start view, a column per camera."""
    views = sorted({v for _, v in gaze}, key=START_VIEWS.index)
    cameras = [c for c in CAMERA_POLICIES if any(k[0] == c for k in gaze)]
    gaze_panels({f"{camera} camera, {view}": gaze.get((camera, view), []) for view in views for camera in cameras}, path,
                "where the optical axis met the table plane (log counts)", columns=len(cameras), table_xy=table_xy)


def pooled(per_seed: list[dict]) -> dict:
    """One row from the rows of several checkpoints: step-weighted means, all episodes, IQM and CIs."""
    steps = sum(m["steps"] for m in per_seed)
    row = {k: float(sum(m[k] * m["steps"] for m in per_seed) / steps) for k in DEFINITIONS if k not in ("mean_return", "success_rate")}
    row.update(mean_return=float(np.mean([r for m in per_seed for r in m["returns"]])),
               success_rate=float(sum(m["success_rate"] * m["episodes"] for m in per_seed) / sum(m["episodes"] for m in per_seed)),
               episodes=sum(m["episodes"] for m in per_seed), steps=steps,
               returns=[r for m in per_seed for r in m["returns"]],
               per_episode={k: [v for m in per_seed for v in m["per_episode"][k]] for k in VISIBILITY})
    row["iqm"], row["ci95"] = {}, {}
    for key in VISIBILITY:
        row["iqm"][key], row["ci95"][key] = iqm_ci(row["per_episode"][key])
    row["seeds"] = [{k: v for k, v in m.items() if k != "per_episode"} for m in per_seed]
    return row


class _QueueProgress:
    """A progress bar's `update(n)` for a worker process: the counts go to the parent's bar via a queue."""

    def __init__(self, queue) -> None:
        self.queue = queue

    def update(self, n: int) -> None:
        self.queue.put(n)


def evaluate_view(checkpoint: str, view: str, cameras, episodes: int, horizon: int, seed: int, look_away_deg: float,
                  min_fraction: float, env_params: dict, progress=None, agent=None) -> tuple[dict, dict]:
    """One checkpoint from one start view, every camera policy: ({camera: metrics}, {camera: gaze points})."""
    agent = agent or load(checkpoint)
    spaces = family_of(agent).spaces_of(agent)
    env = ActiveCameraEnv(EnvConfig(task=spaces.task, image_width=spaces.size, image_height=spaces.size,
                                    action_repeat=spaces.action_repeat, horizon=horizon,
                                    start_yaw_deg=look_away_deg if view == "look_away" else 0.0, **env_params))
    metrics, gaze = {}, {}
    try:
        for camera in cameras:
            metrics[camera], gaze[camera] = run_episodes(agent, env, camera, episodes, seed, min_fraction, progress)
    finally:
        env.close()
    return metrics, gaze


def evaluate(checkpoints: str | list[str], out: Path, episodes: int, horizon: int, seed: int, look_away_deg: float,
             min_fraction: float, cameras=CAMERA_POLICIES, views=START_VIEWS, config: Path | None = None,
             overrides: list[str] = (), workers: int = 0) -> dict:
    """Every checkpoint x camera policy x start view for `episodes` episodes; writes metrics.json and gaze.png.
    `config`, `overrides`: the launch config the checkpoints were trained with and its `--set` assignments
    (its bridge's camera limits, `camera_of`). `workers`: processes running (checkpoint, start view) pairs
    side by side (0: one per CPU core, at most one per pair; 1: all in this process). Every pair has its
    own env and episode seeds, so the metrics do not depend on the number of workers."""
    env_params = camera_of(config, overrides)
    checkpoints = [str(c) for c in ([checkpoints] if isinstance(checkpoints, (str, Path)) else checkpoints)]
    agents = [load(c) for c in checkpoints]
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(view, i) for view in views for i in range(len(checkpoints))]
    workers = min(workers or len(os.sched_getaffinity(0)), len(jobs))
    repeat = family_of(agents[0]).spaces_of(agents[0]).action_repeat
    total = len(agents) * len(cameras) * len(views) * episodes * math.ceil(horizon / repeat)
    args = lambda view, i: (checkpoints[i], view, cameras, episodes, horizon, seed, look_away_deg, min_fraction, env_params)  # noqa: E731
    with tqdm(total=total, desc="evaluating", unit="step", disable=None) as progress:
        if workers == 1:
            done = {job: evaluate_view(*args(*job), progress=progress, agent=agents[job[1]]) for job in jobs}
        else:
            done = _in_workers(jobs, args, workers, progress)
    rows, gaze = {}, {}
    strips = {}
    for view, i in jobs:   # the order of a sequential run, whoever finished first
        metrics, points = done[(view, i)]
        for camera in cameras:
            seen = metrics[camera].pop("seen")
            if camera == "learned" and i == 0 and seen:
                strips[view] = frame_strip(seen, columns=min(10, len(seen)), scale=2)
            rows.setdefault(camera, {}).setdefault(view, []).append(metrics[camera])
            gaze.setdefault((camera, view), []).extend(points[camera])
    results = {camera: {view: pooled(per_seed) for view, per_seed in by_view.items()} for camera, by_view in rows.items()}
    first = agents[0]
    report = {"checkpoint": str(Path(checkpoints[0]).resolve()), "checkpoints": [str(Path(c).resolve()) for c in checkpoints],
              "updates": first.updates, "agent_step": first.step, "task": family_of(first).spaces_of(first).task,
              "episodes": episodes,
              "horizon": horizon, "seed": seed, "config": None if config is None else str(config),
              "camera": dataclasses.asdict(EnvConfig(**env_params).camera), "look_away_deg": look_away_deg,
              "min_fraction": min_fraction, "results": results, "definitions": DEFINITIONS,
              "statistics": "iqm / ci95: interquartile mean of the per-episode values over every checkpoint's episodes, "
                            "stratified-bootstrap 95% CI (rliable, 2000 resamples)"}
    (out / "metrics.json").write_text(json.dumps(report, indent=1))
    gaze_map(gaze, out / "gaze.png")
    to_tensorboard(out / "tensorboard", report, out / "gaze.png", strips)
    return report


def _in_workers(jobs: list, args, workers: int, progress) -> dict:
    """evaluate_view of every job in `workers` spawned processes, their step counts on `progress`."""
    context = multiprocessing.get_context("spawn")    # no forked copy of the parent's torch and GL state
    # batch-1 acting gains nothing from threads: one core per worker
    with context.Manager() as manager, ProcessPoolExecutor(workers, mp_context=context, initializer=torch.set_num_threads,
                                                           initargs=(1,)) as pool:
        queue = manager.Queue()
        futures = {pool.submit(evaluate_view, *args(*job), progress=_QueueProgress(queue)): job for job in jobs}
        pending = set(futures)
        try:
            while pending:
                finished, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
                while not queue.empty():
                    progress.update(queue.get())
                for future in finished:
                    future.result()     # a worker's error surfaces here, naming its cause
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)   # not the queued pairs' minutes before the error
            raise
        return {job: future.result() for future, job in futures.items()}


def evaluation(checkpoints: list[str], args) -> int:
    """sugarl-eval of robosuite checkpoints (its arguments in `args`): metrics.json, gaze.png, TensorBoard
    events and a line per camera policy and start view; exit code 2 for a bad checkpoint or argument."""
    if args.horizon < 1 or not 0 < args.min_fraction < 1 or args.workers < 0:
        print("sugarl-eval: --horizon must be >= 1, --min-fraction in (0, 1) and --workers >= 0", file=sys.stderr)
        return 2
    try:
        report = evaluate(checkpoints, Path(args.out), args.episodes, args.horizon, args.seed, args.look_away_deg,
                          args.min_fraction, cameras=tuple(args.views or CAMERA_POLICIES), config=args.config,
                          overrides=args.set, workers=args.workers)
    except (CheckpointError, ValueError, BrokenProcessPool) as exc:
        print(f"sugarl-eval: {exc}", file=sys.stderr)
        return 2
    for camera, views in report["results"].items():
        for view, m in views.items():
            low, high = m["ci95"]["arm_visible_fraction"]
            print(f"{camera:8s} {view:10s} return {m['mean_return']:7.2f}  success {m['success_rate']:.2f}  gripper in view "
                  f"{m['gripper_in_view_rate']:.2f}  arm {m['arm_visible_fraction']:.2f} (IQM {m['iqm']['arm_visible_fraction']:.2f}, "
                  f"95% CI {low:.2f}-{high:.2f})  object {m['object_in_view_rate']:.2f}")
    print(f"wrote {Path(args.out) / 'metrics.json'}, {Path(args.out) / 'gaze.png'} and TensorBoard events in "
          f"{Path(args.out) / 'tensorboard'}")
    return 0
