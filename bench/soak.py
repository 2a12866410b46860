"""Soak: collect + train (`configs/train.yaml`) for N minutes, sampled every minute.

Each sample: RSS and open file descriptors of every process of the launch (from its pids.json), the
bytes of the run's bags, agent steps/s (the policies' state files) and updates/s (the trainer's
updates.csv) over the last period, and the restarts seen (a pid that changed). At the end the launch
gets Ctrl-C, and the bags left unfinished in any in_progress/ are counted.

Targets (checked and printed; exit code 1 when one is missed), on the samples after the warm-up,
compared as the median of their first third against the median of their last third (one sample is
noisy: the trainer's RSS swings by +-5% from minute to minute with the batches it holds):
- RSS growth < 5% for every process (the first and the last sample are printed too);
- rates flat within noise: steps/s and updates/s within 30%;
- no restart; no unfinished bag left at the end.

Written to the run dir: soak.csv (one row per sample and process) and soak.png.

    .venv/bin/python bench/soak.py [--minutes 30] [--warmup 5] [--period 60] [--paper] [--set key=value ...]

By default the learner runs at toy sizes (the replay fills within minutes, so its memory is flat
after the warm-up; updates take a fraction of the cores); --paper runs train.yaml as it is (the 100k
replay fills for the first ~90 minutes, which is growth by design, not a leak).
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sugarl_ros.core.bags import unfinished_bags  # noqa: E402
from sugarl_ros.core.runs import start_or_resume  # noqa: E402

TOY = {"hidden_dim": 64, "feature_dim": 32, "batch_size": 64, "learning_starts": 500, "replay_size": 2000}
RSS_GROWTH, RATE_DRIFT = 0.05, 0.30


def toy_sets() -> list[str]:
    sets = [f"nodes.{node}.parameters.{k}={v}" for node in ("policy_node", "trainer") for k, v in TOY.items()]
    return sets + ["nodes.trainer.parameters.checkpoint_every=200", "nodes.trainer.parameters.max_updates=10000000"]


def proc_stats(pid: int) -> tuple[int, int] | None:
    """(RSS kB, open fds) of a process; None when it is gone."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
        rss = int(next(line.split()[1] for line in status.splitlines() if line.startswith("VmRSS:")))
        return rss, len(os.listdir(f"/proc/{pid}/fd"))
    except (OSError, StopIteration):
        return None


def agent_steps(run_dir: Path) -> int:
    total = 0
    for state in run_dir.glob("actor_*/policy_state.json"):
        try:
            total += int(json.loads(state.read_text())["agent_step"])
        except (OSError, ValueError, KeyError):
            pass
    return total


def updates(run_dir: Path) -> int:
    path = run_dir / "checkpoints" / "metrics" / "updates.csv"
    try:
        with open(path) as f:
            return max(sum(1 for _ in f) - 1, 0)
    except OSError:
        return 0


def bag_bytes(run_dir: Path) -> int:
    return sum(p.stat().st_size for p in (run_dir / "bags").rglob("*") if p.is_file())


def plot(rows: list[dict], out: Path) -> None:
    from sugarl_ros.core.plots import pyplot

    plt = pyplot()

    fig, axes = plt.subplots(1, 4, figsize=(17, 3.4))
    for label in sorted({r["process"] for r in rows}):
        mine = [r for r in rows if r["process"] == label]
        axes[0].plot([r["minute"] for r in mine], [r["rss_mb"] for r in mine], "o-", ms=3, label=label)
        axes[1].plot([r["minute"] for r in mine], [r["fds"] for r in mine], "o-", ms=3, label=label)
    first = [r for r in rows if r["process"] == rows[0]["process"]]
    minutes = [r["minute"] for r in first]
    axes[2].plot(minutes, [r["steps_per_s"] for r in first], "o-", ms=3, label="agent steps/s")
    axes[2].plot(minutes, [r["updates_per_s"] for r in first], "o-", ms=3, label="updates/s")
    axes[3].plot(minutes, [r["bag_mb"] for r in first], "o-", ms=3)
    for ax, title in zip(axes, ("RSS (MB)", "open file descriptors", "rates", "bags (MB)")):
        ax.set_title(title)
        ax.set_xlabel("minute")
    axes[0].legend(fontsize=7)
    axes[2].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)


def thirds(values: list[float]) -> tuple[float, float]:
    """The medians of the first and the last third of `values`."""
    import statistics

    n = max(len(values) // 3, 1)
    return statistics.median(values[:n]), statistics.median(values[-n:])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--warmup", type=float, default=5.0, help="minutes before RSS growth is counted")
    parser.add_argument("--period", type=float, default=60.0, help="seconds between samples")
    parser.add_argument("--paper", action="store_true", help="train.yaml's own sizes (default: a toy learner)")
    parser.add_argument("--runs-dir", default=str(ROOT / "runs"))
    parser.add_argument("--name", default="soak")
    parser.add_argument("--set", action="append", default=[], help="more sugarl-launch --set overrides")
    args = parser.parse_args()

    run_dir = Path(args.runs_dir) / args.name
    sets = ([] if args.paper else toy_sets()) + [f"runs_dir={args.runs_dir}", f"name={args.name}"] + args.set
    print(start_or_resume(run_dir, False))   # a fresh run (a previous soak kept as <name>.1); the launch continues
    command = [sys.executable, "-m", "sugarl_ros.tools.launch", str(ROOT / "configs" / "train.yaml"), "--resume",
               *[a for s in sets for a in ("--set", s)]]   # in it: its log is there
    run_dir.mkdir(parents=True, exist_ok=True)
    log = open(run_dir / "soak.launch.log", "w")
    launch = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
    rows, first_pids, restarts = [], {}, 0
    start = time.monotonic()
    last = (start, agent_steps(run_dir), updates(run_dir))
    try:
        from tqdm import tqdm
        bar = tqdm(total=int(args.minutes * 60 / args.period), desc="soak", unit="sample")
        while time.monotonic() - start < args.minutes * 60:
            time.sleep(args.period)
            if launch.poll() is not None:
                print(f"the launch ended by itself (exit {launch.returncode}); see {log.name}")
                break
            try:
                pids = {k: v for k, v in json.loads((run_dir / "pids.json").read_text()).items() if v}
            except (OSError, ValueError):
                pids = {}
            for label, pid in pids.items():
                if first_pids.setdefault(label, pid) != pid:
                    restarts += 1
                    first_pids[label] = pid
            now, steps, done = time.monotonic(), agent_steps(run_dir), updates(run_dir)
            rates = ((steps - last[1]) / (now - last[0]), (done - last[2]) / (now - last[0]))
            last = (now, steps, done)
            for label, pid in sorted(pids.items()):
                stats = proc_stats(pid)
                if stats:
                    rows.append({"minute": round((now - start) / 60, 2), "process": label, "pid": pid,
                                 "rss_mb": round(stats[0] / 1024, 1), "fds": stats[1], "bag_mb": round(bag_bytes(run_dir) / 2**20, 1),
                                 "agent_steps": steps, "updates": done, "steps_per_s": round(rates[0], 2),
                                 "updates_per_s": round(rates[1], 3), "restarts": restarts})
            bar.update(1)
            bar.set_postfix(steps_s=f"{rates[0]:.1f}", updates_s=f"{rates[1]:.2f}", restarts=restarts)
        bar.close()
    finally:
        if launch.poll() is None:
            launch.send_signal(signal.SIGINT)
            try:
                launch.wait(timeout=90)
            except subprocess.TimeoutExpired:
                launch.kill()
        log.close()
    left = [p for d in (run_dir / "bags").glob("*") if d.is_dir() for p in unfinished_bags(d)]
    if not rows:
        print("no sample taken")
        return 1
    with open(run_dir / "soak.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    plot(rows, run_dir / "soak.png")

    failures = []
    print(f"\nsoak of {rows[-1]['minute']:.0f} min, samples every {args.period:.0f} s ({run_dir / 'soak.csv'}, soak.png):")
    for label in sorted({r["process"] for r in rows}):
        mine = [r for r in rows if r["process"] == label and r["minute"] >= args.warmup] or \
            [r for r in rows if r["process"] == label]
        early, late = thirds([r["rss_mb"] for r in mine])
        growth = late / early - 1
        print(f"  {label:24s} RSS {early:8.1f} MB -> {late:8.1f} MB ({growth:+.1%}; first/last sample after the warm-up "
              f"{mine[0]['rss_mb']:.1f} / {mine[-1]['rss_mb']:.1f} MB); fds {mine[0]['fds']} -> {mine[-1]['fds']}")
        if growth >= RSS_GROWTH:
            failures.append(f"{label}: RSS grew {growth:.1%} after the warm-up (target < {RSS_GROWTH:.0%})")
    first = [r for r in rows if r["process"] == rows[0]["process"] and r["minute"] >= args.warmup] or rows[:1]
    for key, name in (("steps_per_s", "agent steps/s"), ("updates_per_s", "updates/s")):
        early, end = thirds([r[key] for r in first])
        print(f"  {name}: {early:.2f} in the first third after the warm-up, {end:.2f} in the last")
        if early > 0 and abs(end / early - 1) > RATE_DRIFT:
            failures.append(f"{name} drifted from {early:.2f} to {end:.2f} (target within {RATE_DRIFT:.0%})")
    print(f"  restarts: {restarts}; unfinished bags at the end: {len(left)}; bags {first[-1]['bag_mb']:.0f} MB")
    if restarts:
        failures.append(f"{restarts} restarts")
    if left:
        failures.append(f"unfinished bags left: {[str(p) for p in left]}")
    for line in failures:
        print("  MISSED:", line)
    print("  all targets met" if not failures else f"  {len(failures)} target(s) missed")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
