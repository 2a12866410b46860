"""`sugarl-experiment CONFIG --seeds 0 1 2`: one launch config trained once per seed, then evaluated together.

For each seed k, `sugarl-launch CONFIG` runs with `seed=k` into `<out>/seed_<k>/` (bags, checkpoints,
metrics, logs) until its trainer is done; then `sugarl-eval` takes every seed's final checkpoint at
once, so `<out>/eval/metrics.json` holds per-seed values and the interquartile mean with
stratified-bootstrap 95% CIs over all seeds' evaluation episodes (rliable), and `<out>/summary.json`
the wall times. Nothing is trained outside the launcher: the same nodes, bags and trainer as any run.
A rerun is a fresh experiment (the previous one kept as `<out>.1`, ...); `--resume` keeps the seeds
that finished (their DONE file) and continues the unfinished ones from their checkpoints.
`<out>/config.json` says what the experiment was asked (`launch_config.experiment_record`: the resolved launch config, seeds
and evaluation), so a sweep (`sugarl-sweep --suite robosuite`) knows a finished one for its own.

    sugarl-experiment configs/look.yaml --seeds 0 1 2 --out runs/look [--resume]
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from tqdm import tqdm

from sugarl_ros.core.launch_config import ConfigError, experiment_record, max_updates_of
from sugarl_ros.ros.graph import ros_domain
from sugarl_ros.tools import evaluate
from sugarl_ros.core.runs import RunInUse, holds_run, start_or_resume
from sugarl_ros.core.supervisor import live_launches, tied_to_this_process

ROOT = Path(__file__).resolve().parents[2]


def launch_until_done(config: Path, sets: dict, log: Path, timeout: float, only: str | None = None,
                      progress=None, resume: bool = False) -> float:
    """Run `sugarl-launch config --set k=v ... [--only only] [--resume]` until it exits by itself; returns
    the wall time. Its output goes to `log`; `progress()` is called about once a second. A launch still
    running after `timeout` seconds gets Ctrl-C (TimeoutError); a failed one raises RuntimeError naming the log."""
    command = [sys.executable, "-m", "sugarl_ros.tools.launch", str(config), *(("--only", only) if only else ()),
               *(("--resume",) if resume else ()), *[a for k, v in sets.items() for a in ("--set", f"{k}={v}")]]
    log.parent.mkdir(parents=True, exist_ok=True)
    start = time.monotonic()
    with open(log, "a") as f:   # a resumed run's log goes on
        # the launch stops (SIGTERM: its nodes in their order) if this process is killed outright
        launch = subprocess.Popen(tied_to_this_process(command, signal.SIGTERM), stdout=f, stderr=subprocess.STDOUT, cwd=ROOT)
        try:
            while launch.poll() is None:
                if time.monotonic() - start > timeout:
                    raise TimeoutError(f"{config.name} did not finish within {timeout:.0f} s (see {log})")
                if progress is not None:
                    progress()
                time.sleep(1.0)
        finally:
            if launch.poll() is None:
                launch.send_signal(signal.SIGINT)
                launch.wait(timeout=60)
    if launch.returncode != 0:
        raise RuntimeError(f"the launch failed with exit code {launch.returncode}; see {log}")
    return time.monotonic() - start


def collect_and_train(config: Path, out: Path, overrides: dict, timeout: float, max_updates: int | None = None,
                      resume: bool = False) -> float:
    """Run `sugarl-launch config` into `out` (its parent is the runs dir) until the trainer is done: a fresh
    run (a previous one in `out` kept as `<out>.1`, ...) or, with `resume`, the one there continued; says
    which. Returns the wall time. The launcher's output goes to <out>/launch.log, the trainer's progress
    to a bar."""
    print(start_or_resume(out, resume), flush=True)
    updates_csv = out / "checkpoints" / "metrics" / "updates.csv"
    with tqdm(total=max_updates, desc=f"collect + train {out.name}", unit="update") as bar:
        def progress() -> None:
            done = max(0, sum(1 for _ in open(updates_csv)) - 1) if updates_csv.exists() else 0
            bar.update(done - bar.n)
        # out is prepared above and its launch.log opened: the launcher continues in it (--resume)
        return launch_until_done(config, {"runs_dir": out.parent, "name": out.name, **overrides}, out / "launch.log",
                                 timeout, progress=progress, resume=True)


def trained_in(run_dir: Path) -> float | None:
    """The collect + train seconds a finished seed's DONE file recorded; None if the seed is not done (no
    checkpoint, no DONE file, or one that does not start with the seconds: then it trains again)."""
    try:
        return float((run_dir / "DONE").read_text().split()[0]) if (run_dir / "checkpoints" / "agent.pt").exists() else None
    except (OSError, IndexError, ValueError):
        return None


def wait_for_stopping_launches(path: Path, timeout: float = 60.0) -> None:
    """Wait up to `timeout` s for launches still running in `path` to end: one whose experiment was killed
    (a sweep's dead worker) stops its nodes within its shutdown graces (~20 s). One still running after
    that is another run's, which start_or_resume refuses (RunInUse)."""
    end = time.monotonic() + timeout
    said = False
    while (live := live_launches(path)) and time.monotonic() < end:
        if not said:
            print(f"waiting for the launch still running in {path} (launcher pid {live[0]['pid']}) to stop", flush=True)
            said = True
        time.sleep(0.5)


def check_same_experiment(out: Path, record: dict) -> None:
    """ConfigError unless the experiment in `out` was asked the same (its config.json equals `record` but for
    the seeds, which a resume may add to): --resume never continues another experiment's runs as this one's.
    An experiment from before config.json was written has none, and is continued as before."""
    from sugarl_ros.core.sweep import differences

    path = out / "config.json"
    if not path.exists():
        return
    try:
        recorded = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError(f"--resume: {path} cannot be read ({exc}), so the runs in {out} are not known to be this "
                          "experiment's; resume without --resume for a fresh one (the old one is kept beside it)") from None
    diff = differences({k: v for k, v in recorded.items() if k != "seeds"}, {k: v for k, v in record.items() if k != "seeds"})
    if diff:
        raise ConfigError(f"--resume: the experiment in {out} ran another config ({'; '.join(diff[:4])}); run without "
                          "--resume for a fresh one (the old one is kept beside it), or give it another --out")


def run(config: Path, seeds: list[int], out: Path, overrides: dict, episodes: int, horizon: int, look_away_deg: float,
        timeout: float, min_fraction: float = 0.0015, resume: bool = False) -> dict:
    """Train every seed, evaluate them together; returns the summary (also written to <out>/summary.json,
    last). A fresh experiment unless `resume` (then finished seeds are kept and unfinished ones continued)."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    record = experiment_record(config, overrides, seeds, episodes, horizon, look_away_deg)
    wait_for_stopping_launches(out)
    resumed = resume and holds_run(out)
    if resumed:
        check_same_experiment(out, record)
    print(start_or_resume(out, resume, "experiment"), flush=True)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(record, indent=1))
    total = max_updates_of(config, overrides)
    train_s = {}
    for seed in seeds:
        run_dir = out / f"seed_{seed}"
        recorded = trained_in(run_dir)
        if recorded is not None:
            train_s[seed] = recorded
            print(f"{run_dir}: trained already in {recorded:.0f} s (kept by --resume; without it the experiment starts fresh)")
            continue
        with ros_domain() as domain:   # the caller's ROS_DOMAIN_ID, else one no other process on this machine uses
            print(f"seed {seed}: collect + train in ROS domain {domain}", flush=True)
            train_s[seed] = collect_and_train(config, run_dir, {**overrides, "seed": seed}, timeout, total, resume=resume)
        (run_dir / "DONE").write_text(f"{train_s[seed]:.1f} s\n")
    start = time.monotonic()
    checkpoints = [str(out / f"seed_{seed}" / "checkpoints" / "agent.pt") for seed in seeds]
    evaluate.run(checkpoints, out / "eval", episodes=episodes, horizon=horizon, seed=1000, look_away_deg=look_away_deg,
                 min_fraction=min_fraction, config=config, set=[f"{k}={v}" for k, v in overrides.items()])
    summary = {"config": str(config), "overrides": overrides, "seeds": seeds,
               "train_s": {str(k): round(v, 1) for k, v in train_s.items()}, "eval_s": round(time.monotonic() - start, 1),
               "eval_episodes": episodes, "eval_horizon": horizon, "cpu_count": os.cpu_count()}
    previous = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
    summary["train_s"] = {**previous.get("train_s", {}), **summary["train_s"]}
    # the whole training's wall time, unless part of it ran before (resumed): a sweep's cost estimate
    summary.update(train_wall_s=round(sum(train_s.values()), 1), resumed=resumed)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="sugarl-experiment", description=__doc__.split("\n")[0])
    parser.add_argument("config", type=Path, help="launch config (e.g. configs/look.yaml)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds")
    parser.add_argument("--out", type=Path, help="experiment directory (default runs/<config name>)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="passed to sugarl-launch")
    parser.add_argument("--eval-episodes", type=int, default=3, help="evaluation episodes per camera, start view and seed")
    parser.add_argument("--horizon", type=int, default=200, help="simulator control steps per evaluation episode")
    parser.add_argument("--look-away-deg", type=float, default=60.0)
    parser.add_argument("--timeout", type=float, default=7200, help="seconds one seed's collect + train may take")
    parser.add_argument("--resume", action="store_true",
                        help="keep the finished seeds in --out and continue the others (default: a fresh experiment)")
    args = parser.parse_args(argv)
    overrides = dict(s.split("=", 1) for s in args.set)
    out = (args.out or Path("runs") / args.config.stem).resolve()
    try:
        summary = run(args.config.resolve(), args.seeds, out, overrides, args.eval_episodes, args.horizon, args.look_away_deg,
                      args.timeout, resume=args.resume)
    except (RunInUse, ConfigError) as exc:
        print(f"sugarl-experiment: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(summary, indent=1))
    print(f"wrote {out / 'eval' / 'metrics.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
