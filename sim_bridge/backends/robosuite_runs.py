"""The robosuite suite of `sugarl-sweep` (`--suite robosuite`): launch configs x seeds, each trial one
`sugarl-experiment CONFIG --seeds K` run, and the table of whatever has finished.

A trial is one (config, seed): `sugarl-experiment` into `<storage>/<config name>/seed_<K>/`, which holds
the launch's run (`seed_<K>/`: bags, checkpoints, logs), its evaluation (`eval/metrics.json`), what it
was asked (`config.json`) and, written last, `summary.json`. Its ROS graph is its own (the sweep gives
it a free `ROS_DOMAIN_ID` and localhost discovery), so trials on one host never hear each other. A cut
trial is continued (`--resume`) from its checkpoint; a finished one with the same resolved config is
kept. The summary (`<storage>/summary.md`, `summary.json`) pools each config's finished seeds, as
`sugarl-eval` pools checkpoints: per camera policy and start view the mean return of each seed, the IQM
of the return over every seed's evaluation episodes with its stratified-bootstrap 95% CI (rliable), the
success rate and how often the arm and the task's objects were in view.

    sugarl-sweep --suite robosuite --configs configs/look.yaml configs/demo.yaml --seeds 0 1 2
    sugarl-sweep --config configs/sweeps/robosuite_lift.yaml --address auto --gpus-per-trial 1
"""
from __future__ import annotations

import argparse
import json
import re
import sys
from collections import defaultdict
from pathlib import Path

from sugarl_ros.core.launch_config import experiment_record, load, max_updates_of, parameters_of
from sugarl_ros.core.sweep import Trial

SEED_DIR = re.compile(r"seed_(\d+)")   # a trial's directory (a set-aside earlier run is seed_<K>.<N>)
ROOT = Path(__file__).resolve().parents[2]   # the checkout: where a launch config's relative paths start


def config_path(config: Path) -> Path:
    """A launch config as given (from the working directory), else from the checkout's root; ValueError if neither."""
    for path in (Path(config), ROOT / config):
        if path.is_file():
            return path.resolve()
    raise ValueError(f"launch config {config}: no such file here or under {ROOT}")


def add_sweep_arguments(parser: argparse.ArgumentParser) -> None:
    """The grid's options (beside sugarl-sweep's own)."""
    parser.add_argument("--configs", nargs="+", type=Path, default=[Path("configs/demo.yaml")],
                        help="launch configs of the robosuite backend: one trial per config and seed")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2], help="training seeds")
    parser.add_argument("--set", nargs="+", action="extend", default=[], metavar="KEY=VALUE",
                        help="sugarl-launch overrides for every config (a sweep file's and the command line's add up)")
    parser.add_argument("--eval-episodes", type=int, default=3, help="evaluation episodes per camera, start view and seed")
    parser.add_argument("--horizon", type=int, default=200, help="simulator control steps per evaluation episode")
    parser.add_argument("--look-away-deg", type=float, default=60.0)
    parser.add_argument("--timeout", type=float, default=7200, help="seconds one trial's collect + train may take")


def sweep_trials(args, storage: Path, cpus: int) -> list[Trial]:
    """One trial per config and seed; ValueError names a config that cannot be read or runs another backend."""
    bad = [s for s in args.set if "=" not in s]
    if bad:
        raise ValueError(f"--set takes KEY=VALUE, got {bad}")
    overrides = dict(s.split("=", 1) for s in args.set)
    trials = []
    for config in args.configs:
        path = config_path(config)
        _, cfg = load(str(path), list(args.set))   # ConfigError (a ValueError) names the file and the key
        backend = (parameters_of(cfg, "sim_bridge") or {}).get("backend", "robosuite")
        if backend != "robosuite":
            raise ValueError(f"{config} runs backend {backend}: the robosuite suite takes robosuite launch configs")
        updates = max_updates_of(path, overrides) or 0
        sets = [a for s in args.set for a in ("--set", s)]
        for seed in args.seeds:
            run_dir = Path(storage) / path.stem / f"seed_{seed}"
            # --resume always: it continues whatever the launch got to (bags before any checkpoint too), after
            # waiting for a killed attempt's launch to stop, and starts fresh where nothing is there
            command = (sys.executable, "-m", "sugarl_ros.tools.experiment", str(path), "--seeds", str(seed),
                       "--out", str(run_dir), *sets, "--eval-episodes", str(args.eval_episodes), "--horizon",
                       str(args.horizon), "--look-away-deg", str(args.look_away_deg), "--timeout", str(args.timeout),
                       "--resume")
            trials.append(Trial(key=f"{path.stem}/seed_{seed}", run_dir=run_dir, command=command, steps=updates,
                                resume_flag=None,
                                config=experiment_record(path, overrides, [seed], args.eval_episodes, args.horizon, args.look_away_deg),
                                kind=path.stem, checkpoint=f"seed_{seed}/checkpoints/agent.pt", result="summary.json",
                                progress=f"seed_{seed}/checkpoints/metrics/updates.csv", ros=True))
    return trials


def evaluated(storage: Path) -> list[Path]:
    """Every finished trial's metrics.json under `storage` (`<config>/seed_<K>/eval/metrics.json`)."""
    return [d / "eval" / "metrics.json" for d in sorted(Path(storage).glob("*/seed_*"))
            if SEED_DIR.fullmatch(d.name) and (d / "summary.json").exists() and (d / "eval" / "metrics.json").exists()]


def pooled_rows(reports: dict[int, dict]) -> dict[str, dict[str, dict]]:
    """Per camera policy and start view, the seeds' rows pooled (sugarl-eval's pooling) with the IQM of the
    return over every episode and its CI, and each seed's mean return."""
    from sim_bridge.backends.robosuite_eval import pooled   # torch and robosuite: only for a summary
    from sugarl_ros.core.stats import iqm_ci

    first = next(iter(reports.values()))["results"]
    out: dict[str, dict[str, dict]] = {}
    for camera, by_view in first.items():
        for view in by_view:
            if not all(view in r["results"].get(camera, {}) for r in reports.values()):
                continue   # a row some seed's evaluation lacks
            per_seed = {s: r["results"][camera][view] for s, r in sorted(reports.items())}
            row = pooled(list(per_seed.values()))
            iqm, ci = iqm_ci(row["returns"])
            out.setdefault(camera, {})[view] = {
                "seeds": {s: m["mean_return"] for s, m in per_seed.items()}, "return_iqm": iqm, "return_ci95": ci,
                "episodes": row["episodes"], "success_rate": row["success_rate"],
                **{f"{k}_iqm": row["iqm"][k] for k in ("arm_visible_fraction", "object_in_view_rate")},
                **{f"{k}_ci95": row["ci95"][k] for k in ("arm_visible_fraction", "object_in_view_rate")}}
    return out


def groups(storage: Path) -> dict[str, dict[int, dict]]:
    """The finished seeds' metrics, by config: a config name, or `name (config k)` where seeds of one name ran
    different resolved configs (their records differ beyond the seed), so no row pools different runs."""
    by_record: dict[tuple[str, str], dict[int, dict]] = defaultdict(dict)
    for path in evaluated(storage):
        seed_dir = path.parents[1]
        try:
            record = json.loads((seed_dir / "config.json").read_text())
        except (OSError, ValueError):
            record = {}
        same = json.dumps({k: v for k, v in record.items() if k != "seeds"}, sort_keys=True)
        by_record[(seed_dir.parent.name, same)][int(SEED_DIR.fullmatch(seed_dir.name).group(1))] = json.loads(path.read_text())
    out = {}
    for (name, same), seeds in sorted(by_record.items()):
        variants = sorted(s for n, s in by_record if n == name)
        out[name if len(variants) == 1 else f"{name} (config {variants.index(same) + 1} of {len(variants)})"] = seeds
    return out


def summary(storage: Path, echo: bool = True) -> dict:
    """<storage>/summary.json and summary.md: each config's finished seeds pooled (`pooled_rows`)."""
    storage = Path(storage)
    reports = groups(storage)
    table = {name: {"seeds": sorted(by_seed), "rows": pooled_rows(by_seed),
                    "episodes": next(iter(by_seed.values()))["episodes"], "horizon": next(iter(by_seed.values()))["horizon"]}
             for name, by_seed in sorted(reports.items())}
    (storage / "summary.json").write_text(json.dumps(table, indent=1))
    lines = [f"# Robosuite sweep: {storage}", "",
             "Per config, its finished seeds pooled: the mean return of each seed's evaluation episodes, the IQM of the "
             "return over every seed's episodes with a stratified-bootstrap 95% CI (rliable), the share of episodes "
             "that succeeded and how often the arm and the task's objects were in view (segmentation; IQM over episodes)."]
    for name, entry in table.items():
        lines += ["", f"## {name}: seeds {', '.join(map(str, entry['seeds']))}; {entry['episodes']} episodes a seed, "
                      f"camera and start view, {entry['horizon']} control steps each", "",
                  "| camera | start view | mean return (per seed) | return IQM [95% CI] | success | arm in view | objects in view |",
                  "|---|---|---|---|---|---|---|"]
        for camera, by_view in entry["rows"].items():
            for view, r in by_view.items():
                seeds = ", ".join(f"{v:.1f}" for v in r["seeds"].values())
                lines.append(f"| {camera} | {view} | {sum(r['seeds'].values()) / len(r['seeds']):.1f} ({seeds}) | "
                             f"{r['return_iqm']:.1f} [{r['return_ci95'][0]:.1f}, {r['return_ci95'][1]:.1f}] | "
                             f"{r['success_rate']:.2f} | {r['arm_visible_fraction_iqm']:.2f} | {r['object_in_view_rate_iqm']:.2f} |")
    (storage / "summary.md").write_text("\n".join(lines) + "\n")
    if echo:
        print("\n".join(lines))
    return table
