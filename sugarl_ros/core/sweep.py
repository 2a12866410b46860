"""The trials of a sweep and what state each is in (pure: no Ray, no ROS; `sugarl_ros.tools.sweep` runs them).

A backend's suite (`backends.suite(name)`: the atari one, or robosuite's launch configs) turns a grid into
`Trial`s: one run directory of its own train command each, with the config that command records (its
`record`, `config.json`). A trial is

- done: its `result` (`eval.json`) exists and its recorded config equals the requested one;
- mismatch: a run is there whose recorded config differs (named key by key); never reused, never overwritten;
- resume: a checkpoint is there beside the record (the train command continues it with `--resume`); a
  checkpoint without a record is a mismatch (a run not known to be this trial's is never continued);
- new: nothing to continue (a run cut before its first checkpoint starts again; the train command keeps
  what was there beside it).
"""
from __future__ import annotations

import json
import math
import statistics
from dataclasses import dataclass, field
from pathlib import Path

STATES = ("done", "mismatch", "resume", "new")


@dataclass(frozen=True)
class Trial:
    """One point of a grid: a run directory and the command that fills it."""

    key: str                          # its name in the grid, e.g. "boxing/fovea30_paper/sugarl/seed_0"
    run_dir: Path                     # where the train command writes (config.json, the checkpoint, eval.json)
    command: tuple[str, ...]          # the train command (argv), without the resume flag
    config: dict                      # what config.json must say for the run to count as this trial
    steps: int                        # agent steps of training (the cost estimate scales with it)
    kind: str                         # trials of one kind cost alike per step (for the estimate), e.g. "fovea30_paper/sugarl"
    resume_flag: str | None = "--resume"  # added to the command where a checkpoint is there (None: the command resumes itself)
    checkpoint: str = "agent.pt"      # the run's checkpoint, in run_dir
    record: str = "config.json"       # the config the command recorded, in run_dir (JSON)
    result: str = "eval.json"         # written last, when the run is evaluated (JSON; its train_wall_s, resumed)
    progress: str = "episodes.csv"    # a CSV whose last row's first column is the step the run has reached (of steps)
    ros: bool = False                 # a launch-config trial: a ROS graph of its own (ROS_DOMAIN_ID, localhost discovery)
    implied: dict = field(default_factory=dict)  # dotted key -> what a config recorded before that key existed meant


def plain(value):
    """A value as JSON gives it back (tuples as lists), so a requested config compares with a recorded one."""
    return json.loads(json.dumps(value))


def differences(recorded, requested, prefix: str = "", implied: dict | None = None) -> list[str]:
    """Where a recorded config differs from the requested one: 'agent.lr 0.001 (asked 0.0001)', ... A key the
    record lacks counts as its `implied` value (dotted key: what a record of before that key meant)."""
    implied = implied or {}
    if isinstance(recorded, dict) and isinstance(requested, dict):
        out = []
        for key in sorted(set(recorded) | set(requested), key=str):
            name = f"{prefix}.{key}" if prefix else str(key)
            if key not in recorded and name in implied:
                out += differences(implied[name], requested[key], name)
            elif key not in recorded:
                out.append(f"{name} missing (asked {requested[key]!r})")
            elif key not in requested:
                out.append(f"{name} {recorded[key]!r} (not asked)")
            else:
                out += differences(recorded[key], requested[key], name, implied)
        return out
    same = recorded == requested or (isinstance(recorded, float) and isinstance(requested, float)
                                     and (math.isclose(recorded, requested, rel_tol=1e-12, abs_tol=1e-12)
                                          or math.isnan(recorded) and math.isnan(requested)))
    return [] if same else [f"{prefix} {recorded!r} (asked {requested!r})"]


def state(trial: Trial) -> tuple[str, str]:
    """(one of STATES, why) of a trial's run directory as it is now."""
    d = trial.run_dir
    recorded_path = d / trial.record
    if recorded_path.exists():
        try:
            recorded = json.loads(recorded_path.read_text())
        except (OSError, ValueError) as exc:
            return "mismatch", f"{recorded_path} cannot be read: {exc}"
        diff = differences(recorded, plain(trial.config), implied=plain(trial.implied))
        if diff:
            shown = "; ".join(diff[:4]) + (f"; and {len(diff) - 4} more" if len(diff) > 4 else "")
            return "mismatch", f"{recorded_path} differs from the requested config: {shown}"
        if (d / trial.result).exists():
            return "done", str(d / trial.result)
    elif (d / trial.checkpoint).exists():
        return "mismatch", f"{d / trial.checkpoint} is there without its record {recorded_path}: not known to be this trial's"
    if (d / trial.checkpoint).exists():
        return "resume", f"continues {d / trial.checkpoint}"
    return "new", ""


def wall_seconds(trial: Trial) -> float | None:
    """The training's wall seconds of a finished trial, as its result records them (None: unknown or resumed)."""
    try:
        result = json.loads((trial.run_dir / trial.result).read_text())
    except (OSError, ValueError):
        return None
    seconds = result.get("train_wall_s")
    return None if seconds is None or result.get("resumed") else float(seconds)


def estimates(trials: list[Trial]) -> dict[str, float | None]:
    """Estimated wall seconds of each trial (by key): its kind's median seconds per step over the finished,
    unresumed trials of the same kind here, times its steps (None: no such trial finished yet)."""
    per_step: dict[str, list[float]] = {}
    for t in trials:
        seconds = wall_seconds(t)
        if seconds is not None and t.steps > 0:
            per_step.setdefault(t.kind, []).append(seconds / t.steps)
    return {t.key: statistics.median(per_step[t.kind]) * t.steps if t.kind in per_step else None for t in trials}


def trial_env(base: dict, cpus: int, ros_domain: int | None = None) -> dict:
    """The environment a trial's command runs in: its threads set to the CPUs it was given, and a
    launch-config trial's ROS graph kept to itself (its own ROS_DOMAIN_ID, discovery on this host only)."""
    env = {**base, **{k: str(cpus) for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")}}
    if ros_domain is not None:
        env.update(ROS_DOMAIN_ID=str(ros_domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return env
