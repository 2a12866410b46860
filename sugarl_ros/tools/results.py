"""`python -m sugarl_ros.tools.results`: docs/results.md, generated from the metrics files of the runs it names.

Experiments (each `sugarl-experiment CONFIG` with its seeds into `runs/results/<name>/`; `--run NAME`
trains and evaluates it, `--write` (the default) regenerates the document from whatever has been run):

- `look`: configs/look.yaml, 5 seeds: the camera learns to look from r_sugarl alone (random arm,
  env reward off), against a random view, the fixed view and a raster sweep; its ablations (3 seeds
  each): `look_pair`, the inverse model on the frame pair (`inverse_frames: pair`), and `look_still`,
  the camera held still through the warm-up (`warmup_camera: still`).
- `lift_sugarl`, `lift_random_view`, `lift_single_policy`, `lift_no_sugarl`: joint SUGARL on Lift at a
  CPU size (configs/demo.yaml) and its baselines, run the same way; `lift_information`: the same with
  the look experiment's reward (`sugarl_reward: information`) in place of the paper's -error.
- `paper_lift`: configs/paper_lift.yaml, the paper's settings; only on a CUDA machine.
- section (d): every `sugarl-atari train` run in `runs/atari/` (SUGARL-DQN, SUGARL-SAC and their baselines on Atari).

Every number in results.md is read from `runs/results/<name>/eval/metrics.json`, `summary.json`,
each seed's `checkpoints/metrics/updates.csv` and, for the Lift training curves, its bags (each
episode's return and whether the cube's start was in the camera's field of view); an experiment not
run yet is said to be not run. Those files (and the plots, and the curves as `lift_curves.csv`) are
copied beside the document, into `docs/results/`, so the numbers' sources are in the repository
(runs/ is not). A section none of whose experiments is in runs/results/ (a fresh clone) is kept as it
was last generated, so `--run look` on a fresh clone regenerates section (a) and keeps (b) and (c).
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
import platform
import re
import shutil
import sys
from pathlib import Path

import numpy as np

from sugarl_ros.core import backends
from sugarl_ros.core.stats import cell, iqm_ci

ROOT = Path(__file__).resolve().parents[2]
RUNS = ROOT / "runs" / "results"
DOC = ROOT / "docs" / "results.md"
VIS = ("arm_visible_fraction", "gripper_in_view_rate", "object_in_view_rate")

AGENT_NODES = ("policy_node", "trainer")   # the nodes that hold an AgentConfig
EXPERIMENTS = {
    "look": ("configs/look.yaml", [0, 2, 4, 6, 8], {}),   # actors: 2 (group k runs seed + k): no seed shared
    # ablations, each one choice of look.yaml set back: the inverse model reads the frame pair (its choice
    # before `difference`); the camera is held still through the warm-up (its choice before `sweep`)
    "look_pair": ("configs/look.yaml", [0, 2, 4], {f"nodes.{n}.parameters.inverse_frames": "pair" for n in AGENT_NODES}),
    "look_still": ("configs/look.yaml", [0, 2, 4], {f"nodes.{n}.parameters.warmup_camera": "still" for n in AGENT_NODES}),
    "lift_sugarl": ("configs/demo.yaml", [0, 1], {}),
    "lift_random_view": ("configs/demo.yaml", [0, 1], {f"nodes.{n}.parameters.sensory_policy": "random" for n in AGENT_NODES}),
    "lift_single_policy": ("configs/demo.yaml", [0, 1], {f"nodes.{n}.parameters.single_policy": "true" for n in AGENT_NODES}),
    "lift_no_sugarl": ("configs/demo.yaml", [0, 1], {f"nodes.{n}.parameters.sugarl_reward": "none" for n in AGENT_NODES}),
    # not a baseline: the look experiment's reward (what seeing adds over the blind guess) instead of the paper's -error
    "lift_information": ("configs/demo.yaml", [0, 1], {f"nodes.{n}.parameters.sugarl_reward": "information" for n in AGENT_NODES}),
    "paper_lift": ("configs/paper_lift.yaml", [0], {}),
}


def baselines(metrics: dict) -> list[str]:
    """The baseline views an evaluation ran (metrics.json `results`, in its order: every view but the
    checkpoint's own)."""
    return [v for v in metrics["results"] if v != "learned"]


def run(name: str, seeds: list[int] | None) -> None:
    from sugarl_ros.tools.experiment import run as run_experiment

    config, default_seeds, overrides = EXPERIMENTS[name]
    if name == "paper_lift":
        import torch

        if not torch.cuda.is_available():
            raise SystemExit("paper_lift runs the paper's settings and needs a CUDA machine (this one has none)")
    run_experiment(ROOT / config, seeds or default_seeds, RUNS / name, overrides, episodes=3, horizon=200,
                   look_away_deg=60.0, timeout=4 * 3600)


def iqm_cell(row: dict, key: str) -> str:
    """A table cell for one metric of a metrics.json row: 'IQM [CI low, CI high]'."""
    return cell(row["iqm"][key], row["ci95"][key])


def _load(runs: Path, name: str) -> tuple[dict, dict] | None:
    folder = runs / name
    if not (folder / "eval" / "metrics.json").exists():
        return None
    return json.loads((folder / "eval" / "metrics.json").read_text()), json.loads((folder / "summary.json").read_text())


def _curves(runs: Path, name: str, seeds: list[int]) -> dict[int, list[dict]]:
    out = {}
    for seed in seeds:
        path = runs / name / f"seed_{seed}" / "checkpoints" / "metrics" / "updates.csv"
        if path.exists():
            out[seed] = list(csv.DictReader(open(path)))
    return out


def informative_since(rows: list[dict]) -> int | None:
    """The update at which a run's held-out inverse error first beat the blind guess (updates.csv's last
    row): -1 if it never did, None without a held-out model (no r_sugarl)."""
    value = rows[-1].get("informative_since") if rows else None
    return int(float(value)) if value not in ("", None) else None


def training_lines(runs: Path, name: str, seeds: list[int], label: str = "Training") -> list[str]:
    """Per seed, over the last tenth of its updates (updates.csv): the held-out inverse error against the
    blind guess, the update at which the held-out error first beat it, and the n-step r_env and
    beta r_sugarl returns in the TD target."""
    curves = _curves(runs, name, seeds)
    if not curves:
        return []
    lines = ["", f"{label}, per seed (last tenth of the updates): held-out inverse error / blind guess, the update at "
             "which the held-out error first beat the blind guess, the n-step r_env and beta r_sugarl returns in the "
             "TD target:", ""]
    for seed, rows in curves.items():
        tail = rows[-max(1, len(rows) // 10):]

        def mean(key: str) -> float:
            values = [float(r[key]) for r in tail if r.get(key) not in ("", None)]
            return float(np.mean(values)) if values else float("nan")

        text = lambda v: f"{v:.3f}" if np.isfinite(v) else "n/a"  # noqa: E731
        held, blind = mean("inverse_heldout_error"), mean("inverse_blind_error")
        since = informative_since(rows)
        gate = ("no held-out model" if since is None else f"informative from update {since}" if since >= 0
                else "the held-out error never beat the blind guess")
        lines.append(f"- seed {seed}: {text(held)} / {text(blind)} = {text(held / blind)}; {gate}"
                     f"; r_env {text(mean('nstep_r_env'))}, beta r_sugarl {text(mean('nstep_r_sugarl'))} "
                     f"([curves](results/{name}/seed_{seed}_learning_curves.png))")
    return lines


def look_section(lines: list[str], runs: Path, doc: Path = DOC) -> None:
    lines += ["## (a) Learning to look (`configs/look.yaml`)", ""]
    loaded = _load(runs, "look")
    if loaded is None:
        lines += ["Not run yet: `python -m sugarl_ros.tools.results --run look`.", ""]
        return
    metrics, summary = loaded
    seeds = summary["seeds"]
    lines += [f"Command: `python -m sugarl_ros.tools.results --run look` (`sugarl-experiment configs/look.yaml --seeds "
              f"{' '.join(map(str, seeds))}`). Training wall time per seed: "
              + ", ".join(f"seed {s}: {float(t) / 60:.1f} min" for s, t in summary["train_s"].items())
              + f"; evaluation {summary['eval_s'] / 60:.1f} min. {metrics['episodes']} evaluation episodes per camera, start "
              f"view and seed ({metrics['horizon']} control steps), seeds {metrics['seed']}..{metrics['seed'] + metrics['episodes'] - 1}.",
              "", "IQM over all seeds' evaluation episodes [stratified-bootstrap 95% CI] (rliable), then the per-seed means:", "",
              "| camera | start view | arm visible | gripper in view | object in view | arm visible per seed |",
              "|---|---|---|---|---|---|"]
    for camera, views in metrics["results"].items():
        for view, m in views.items():
            per_seed = ", ".join(f"{s['arm_visible_fraction']:.2f}" for s in m["seeds"])
            lines.append(f"| {camera} | {view} | {iqm_cell(m, VIS[0])} | {iqm_cell(m, VIS[1])} | {iqm_cell(m, VIS[2])} | {per_seed} |")
    learned, random = metrics["results"]["learned"]["look_away"], metrics["results"]["random"]["look_away"]
    ratio = learned["iqm"][VIS[0]] / random["iqm"][VIS[0]] if random["iqm"][VIS[0]] > 0 else float("inf")
    apart = learned["ci95"][VIS[0]][0] > random["ci95"][VIS[0]][1]
    measured = f"{ratio:.2f}x" if ratio < float("inf") else \
        f"learned {learned['iqm'][VIS[0]]:.2f} against random 0.00 (no ratio)"
    lines += ["", f"Goal: from the look-away start the learned camera keeps the arm in view on >= 2x the steps of the random "
              f"view with CIs apart. Measured: {measured}, CIs {'apart' if apart else 'overlapping'}: "
              f"**{'met' if ratio >= 2 and apart else 'not met'}**.", ""]
    for view in metrics["results"]["learned"]:
        for baseline in baselines(metrics):
            if metrics["results"][baseline][view]["iqm"][VIS[0]] >= \
                    metrics["results"]["learned"][view]["iqm"][VIS[0]]:
                lines.append(f"- From {view} the {baseline} camera keeps the arm in view at least as often as the learned one.")
        for seed, mine, theirs in zip(seeds, metrics["results"]["learned"][view]["seeds"], metrics["results"]["random"][view]["seeds"]):
            if mine[VIS[0]] <= theirs[VIS[0]]:
                lines.append(f"- Seed {seed} from {view}: the learned camera kept the arm in view on {mine[VIS[0]]:.2f} of the "
                             f"steps, no more than the random view ({theirs[VIS[0]]:.2f}).")
    lines += training_lines(runs, "look", seeds)
    lines += ["", "![where the optical axis met the table](results/look/gaze.png)", ""]
    ablation_section(lines, runs, doc)


def ablation_section(lines: list[str], runs: Path, doc: Path) -> None:
    """The look experiment's ablations (LOOK_RUNS), each configs/look.yaml with one choice set back: the
    learned camera from look_away and, from the bags, where the camera looked while it trained."""
    skipped: list[str] = []
    curves = episode_curves(runs, doc, LOOK_RUNS, "look_curves", ("cube_in_view", "turn_deg"),
                            "configs/look.yaml, training episodes (mean of the last 5), one line per seed", skipped, smooth=5)
    loaded = {name: _load(runs, name) for name in LOOK_RUNS}
    lines += ["### Ablations", "",
              "Each is `configs/look.yaml` with one choice set back (`python -m sugarl_ros.tools.results --run NAME`): "
              "look_pair reads the frame pair (o_t, o_t+1) instead of o_t+1 and the difference (`inverse_frames: pair`); "
              "look_still holds the camera still through the warm-up (`warmup_camera: still`), so the critic has seen "
              "no sensory action when learning starts. Learned camera from look_away, arm visible: IQM [95% CI] and per "
              "seed; the update at which the held-out inverse model first beat the blind guess, per seed (-1: never); "
              "the last 5 training episodes per seed, from the bags: the cube's start in view and the camera's turn per "
              "agent step (5 deg is the limit: a camera spinning); and the cube's start in view over the warm-up's "
              "episodes (what the inverse model first learns from).", "",
              "| run | inverse frames | warm-up camera | arm visible, look_away | per seed | r_sugarl from update | "
              "cube in view, last 5 training episodes | turn per step (deg), last 5 training episodes | cube in view, "
              "warm-up |", "|---|---|---|---|---|---|---|---|---|"]
    for name, found in loaded.items():
        if found is None:
            lines.append(f"| {name} | | | not run yet (`python -m sugarl_ros.tools.results --run {name}`) | | | | | |")
            continue
        metrics, summary = found
        m = metrics["results"]["learned"]["look_away"]
        given = trainer_parameters(runs, name)
        last = {key: ", ".join(f"{np.mean([r[key] for r in rows[-5:]]):.2f}" for rows in curves.get(name, {}).values()) or "n/a"
                for key in ("cube_in_view", "turn_deg")}
        starts = given.learning_starts if given else -1
        warm = ", ".join(f"{np.mean([r['cube_in_view'] for r in rows if r['agent_step'] <= starts]):.2f}"
                         for rows in curves.get(name, {}).values() if any(r["agent_step"] <= starts for r in rows)) or "n/a"
        gates = ", ".join(str(informative_since(rows)) for rows in _curves(runs, name, summary["seeds"]).values()) or "n/a"
        lines.append(f"| {name} | {given.inverse_frames if given else '?'} | {given.warmup_camera if given else '?'} "
                     f"| {iqm_cell(m, VIS[0])} | {', '.join(f'{x[VIS[0]]:.2f}' for x in m['seeds'])} | {gates} "
                     f"| {last['cube_in_view']} | {last['turn_deg']} | {warm} |")
    for name in LOOK_RUNS[1:]:
        if loaded[name] is not None:
            lines += training_lines(runs, name, loaded[name][1]["seeds"], label=f"Training of {name}")
    lines += [""]
    if skipped:
        lines += ["Bags left out of the curves (the trainer skips them too): " + "; ".join(skipped), ""]
    if curves:
        lines += ["![look training curves](results/look_curves.png)", ""]


def trainer_parameters(runs: Path, name: str):
    """The AgentConfig an experiment's trainer was launched with (its first seed's params/trainer.yaml
    over the defaults); None when no seed of it has run."""
    import yaml

    from sugarl_ros.core.config import AgentConfig

    for path in sorted((runs / name).glob("seed_*/params/trainer.yaml")):
        given = next(iter(yaml.safe_load(path.read_text()).values()))["ros__parameters"]
        fields = {f.name for f in dataclasses.fields(AgentConfig)}
        return AgentConfig(**{k: v for k, v in given.items() if k in fields})
    return None


LOOK_RUNS = ("look", "look_pair", "look_still")   # the experiment, then its ablations
LIFT_RUNS = ("lift_sugarl", "lift_random_view", "lift_single_policy", "lift_no_sugarl", "lift_information")
TABLE_TOP_Z = 0.8   # robosuite's table_offset z for the single-arm tasks
# Lift's cube at reset: the table top plus the cube's half height (0.02), within 3 cm of the table centre
CUBE_START = np.array([0.0, 0.0, TABLE_TOP_Z + 0.02])


def recorded_episodes(run_dir: Path, skipped: list[str] | None = None) -> list[tuple[int, list, np.ndarray]]:
    """Every complete episode with camera poses that a run's actors recorded (`bags/<group>/`), in the
    order the episodes began: (agent steps collected up to its end, its observations, the camera K).
    A bag the trainer would skip (BagError) is skipped here too, its reason appended to `skipped`."""
    from sugarl_ros.core.bags import BagError, finished_bags
    from sugarl_ros.core.ingest import read_episodes

    found = []
    for bag in (b for group in sorted((run_dir / "bags").glob("*")) for b in finished_bags(group)):
        try:
            read = read_episodes(bag)
        except BagError as exc:
            if skipped is not None:
                skipped.append(str(exc).replace(f"{ROOT}/", ""))
            continue
        found += [(ep, read.intrinsics) for ep in read.episodes if read.intrinsics is not None
                  and ep[0].pose is not None and (ep[-1].terminated or ep[-1].truncated)]
    found.sort(key=lambda e: e[0][0].stamp)
    collected = np.cumsum([len(ep) - 1 for ep, _ in found])
    return [(int(n), ep, k) for n, (ep, k) in zip(collected, found)]


def training_episodes(run_dir: Path, skipped: list[str] | None = None) -> list[dict]:
    """Per recorded episode (`recorded_episodes`): the agent steps collected up to its end, its env
    return, the fraction of its observations whose camera had the cube's start position in its field
    of view (`camera.in_view` on the recorded pose and intrinsics) and how far the camera turned per
    agent step (the mean of |the change of the optical axis's heading|, degrees; ~5 when it spins at
    the paper's 5 degree limit)."""
    from sugarl_ros.core.camera import CameraPose, in_view, wrap_angle

    rows = []
    for steps, ep, k in recorded_episodes(run_dir, skipped):
        h, w = ep[0].rgb.shape[:2]
        yaw = [CameraPose.from_optical(o.pose).yaw for o in ep]
        turns = [abs(wrap_angle(b - a)) for a, b in zip(yaw[:-1], yaw[1:])]
        rows.append({"agent_step": steps, "return": float(sum(o.reward for o in ep[1:])),
                     "cube_in_view": float(np.mean([in_view(o.pose, k, w, h, CUBE_START) for o in ep])),
                     "turn_deg": float(np.degrees(np.mean(turns))) if turns else 0.0})
    return rows


CURVE_LABELS = {"return": "episode return (env reward)", "cube_in_view": "cube's start in the field of view",
                "turn_deg": "camera turn per agent step (deg)"}


def episode_curves(runs: Path, doc: Path, names, stem: str, keys: tuple[str, ...], title: str,
                   skipped: list[str], smooth: int = 1) -> dict[str, dict[int, list[dict]]]:
    """The training episodes (`training_episodes`, from the bags) of each finished seed of the runs
    `names`, written to docs/results/<stem>.csv and plotted (each of `keys` against agent steps, one line
    per seed, a running mean over `smooth` episodes) to docs/results/<stem>.png; the reasons of damaged
    bags left out are appended to `skipped`."""
    curves = {name: {int(d.name.split("_")[1]): training_episodes(d, skipped) for d in sorted((runs / name).glob("seed_*"))
                     if (d / "DONE").exists()} for name in names}
    curves = {name: seeds for name, seeds in curves.items() if seeds}
    if not curves:
        return {}
    folder = doc.parent / doc.stem
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / f"{stem}.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["run", "seed", "agent_step", *keys])
        for name, seeds in curves.items():
            for seed, rows in seeds.items():
                writer.writerows([name, seed, r["agent_step"], *(f"{r[key]:.4f}" for key in keys)] for r in rows)
    from sugarl_ros.core.plots import pyplot

    plt = pyplot()

    fig, axes = plt.subplots(1, len(keys), figsize=(5.5 * len(keys), 3.6))
    for key, ax in zip(keys, np.atleast_1d(axes)):
        label = CURVE_LABELS[key]
        for i, (name, seeds) in enumerate(curves.items()):
            for j, rows in enumerate(seeds.values()):
                values = np.array([r[key] for r in rows])
                if smooth > 1:   # the mean of the last `smooth` episodes (fewer at the start)
                    values = np.array([values[max(0, t - smooth + 1): t + 1].mean() for t in range(len(values))])
                ax.plot([r["agent_step"] for r in rows], values, color=f"C{i}", alpha=0.8, lw=1,
                        label=name if j == 0 else None)
        ax.set_xlabel("agent steps collected")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(folder / f"{stem}.png", dpi=100)
    plt.close(fig)
    return curves


def _return_cell(row: dict) -> tuple[str, float, list[float]]:
    iqm, ci = iqm_ci(row["returns"])
    return cell(iqm, ci), iqm, ci


def lift_section(lines: list[str], runs: Path, doc: Path = DOC) -> None:
    lines += ["## (b) Joint SUGARL on Lift at a CPU size (`configs/demo.yaml`), against its baselines", ""]
    loaded = {name: _load(runs, name) for name in LIFT_RUNS}
    skipped: list[str] = []
    curves = episode_curves(runs, doc, LIFT_RUNS, "lift_curves", ("return", "cube_in_view"),
                            "Lift at configs/demo.yaml's size: training episodes, one line per seed", skipped)
    rows, returns = [], {}
    for name, found in loaded.items():
        if found is None:
            rows.append(f"| {name} | not run yet (`python -m sugarl_ros.tools.results --run {name}`) | | | | | |")
            continue
        metrics, summary = found
        m = metrics["results"]["learned"]
        cells = {view: _return_cell(m[view]) for view in ("sideview", "look_away")}
        returns[name] = cells
        last = [np.mean([r["cube_in_view"] for r in seed_rows[-5:]]) for seed_rows in curves.get(name, {}).values()]
        rows.append(f"| {name} | {len(summary['seeds'])} | {metrics['agent_step']} ({metrics['updates']}) "
                    f"| {cells['sideview'][0]} / {cells['look_away'][0]} "
                    f"| {m['sideview']['success_rate']:.2f} / {m['look_away']['success_rate']:.2f} "
                    f"| {iqm_cell(m['sideview'], VIS[1])} / {iqm_cell(m['look_away'], VIS[1])} "
                    f"| {', '.join(f'{v:.2f}' for v in last) or 'n/a'} "
                    f"| {np.mean([float(t) for t in summary['train_s'].values()]) / 60:.1f} min |")
    lines += ["Each run is `sugarl-experiment configs/demo.yaml` with one switch (`--run NAME`; lift_random_view: "
              "`sensory_policy: random`, lift_single_policy: `single_policy: true`, lift_no_sugarl: `sugarl_reward: none`; "
              "lift_information, not a baseline: `sugarl_reward: information`, the look experiment's reward, in place of "
              "the paper's -error), "
              "evaluated by `sugarl-eval` with the run's own camera policy; returns and visibility: IQM over all seeds' "
              "evaluation episodes [stratified-bootstrap 95% CI] (rliable).", "",
              "| run | seeds | agent steps (updates) per seed | eval return sideview / look-away | success sideview / look-away "
              "| gripper in view sideview / look-away | cube in view, last 5 training episodes, per seed | train time per seed |",
              "|---|---|---|---|---|---|---|---|", *rows, ""]
    if returns:
        ranked = sorted(returns, key=lambda name: -returns[name]["sideview"][1])
        lines += ["Ranked by evaluation return from sideview (IQM): " + " > ".join(
            f"{name} {returns[name]['sideview'][1]:.2f}" for name in ranked) + ".", ""]
    if "lift_sugarl" in returns:
        mine = returns["lift_sugarl"]
        for name, theirs in returns.items():
            if name == "lift_sugarl":
                continue
            for view in ("sideview", "look_away"):
                (_, a, ca), (_, b, cb) = mine[view], theirs[view]
                if a <= b or ca[0] <= cb[1]:
                    lines.append(f"- From {view}, lift_sugarl does not beat {name} on return: {cell(a, ca)} "
                                 f"against {cell(b, cb)}" + (" (CIs overlap)" if a > b else "") + ".")
        metrics, _ = loaded["lift_sugarl"]
        lines += ["", f"Where the learned camera stands after {metrics['agent_step']} agent steps ({metrics['updates']} updates), "
                  "lift_sugarl's checkpoint with each camera policy (gripper in view):", "",
                  "| camera | sideview | look-away | return sideview / look-away |", "|---|---|---|---|"]
        for camera, views in metrics["results"].items():
            lines.append(f"| {camera} | {iqm_cell(views['sideview'], VIS[1])} | {iqm_cell(views['look_away'], VIS[1])} "
                         f"| {views['sideview']['mean_return']:.2f} / {views['look_away']['mean_return']:.2f} |")
        lines.append("")
        for camera in baselines(metrics):
            for view in ("sideview", "look_away"):
                if metrics["results"][camera][view]["iqm"][VIS[1]] >= \
                        metrics["results"]["learned"][view]["iqm"][VIS[1]]:
                    lines.append(f"- From {view} the {camera} camera keeps the gripper in view at least as often as the learned one.")
    for name in ("lift_sugarl", "lift_information"):
        if loaded.get(name) is not None:
            lines += training_lines(runs, name, loaded[name][1]["seeds"], f"Training of {name}")
    info = _curves(runs, "lift_information", loaded["lift_information"][1]["seeds"]) if loaded.get("lift_information") else {}
    if info and "lift_no_sugarl" in returns and all(informative_since(rows) == -1 for rows in info.values()):
        lines += ["", "In no seed of lift_information did the held-out error beat the blind guess, so its camera reward "
                  "stayed 0: its TD targets held the env reward alone, as lift_no_sugarl's do. The gap between their returns "
                  f"from sideview ({returns['lift_information']['sideview'][1]:.2f} against "
                  f"{returns['lift_no_sugarl']['sideview'][1]:.2f}) shows how far two runs with the same targets lie apart "
                  f"with {len(info)} seeds at this size."]
    if curves:
        lines += ["", "Training curves (from the bags: each episode's env return, and the fraction of its steps whose camera "
                  "had the cube's start position in its field of view, occlusion not considered):", "",
                  "![Lift training curves](results/lift_curves.png)"]
    if skipped:
        lines += ["", "Damaged bags, left out of the curves as the trainer left them out of training:", "",
                  *[f"- {reason}" for reason in skipped]]
    lines.append("")


def paper_section(lines: list[str], runs: Path, doc: Path = DOC) -> None:
    lines += ["## (c) The paper's Lift run (`configs/paper_lift.yaml`)", ""]
    loaded = _load(runs, "paper_lift")
    if loaded is None:
        lines += ["Not run: it needs a CUDA machine (`python -m sugarl_ros.tools.results --run paper_lift` there). No GPU "
                  "was available to this project's runs so far.", ""]
        return
    metrics, _ = loaded
    m = metrics["results"]["learned"]
    lines += [f"Return sideview {m['sideview']['mean_return']:.1f}, look-away {m['look_away']['mean_return']:.1f}; gripper in "
              f"view {iqm_cell(m['sideview'], VIS[1])} / {iqm_cell(m['look_away'], VIS[1])}.", ""]


# what a section (d) table's observation is, by the runs' profile (sugarl-atari train --profile)
PVM_NOTE = {"ours": "Profile ours: the PVM stacks the last 4 canvases, each crop at its own position (the reference code crops a "
                    "4-frame stack at the newest position and takes the max of 3: `--profile paper`), so scores compare with "
                    "the paper's only loosely.",
            "paper": "Profile paper: the observation is the last 4 frames cut at the newest crop position, fused by the max "
                     "over 3 steps (the reference's), the crop starts at (0, 0), r_sugarl in-sample, fp32, one coin."}


def atari_section(lines: list[str], runs: Path, doc: Path = DOC) -> None:
    """The SUGARL agents (SUGARL-DQN, SUGARL-SAC) against the baselines on active-vision Atari: every
    `sugarl-atari train` run under `runs/atari/` (its summary: returns per seed, DQN-full- and
    human-normalised IQM with CIs, KL, the shares of greedy steps whose crop showed the player, ball and
    opponent, gaze maps), the budget against the paper's, the held-out inverse
    error against the blind guess at the end of training, the plain statement of which method scored
    best, and the 2D learning-to-look table of the `look` runs."""
    suite = backends.suite("atari")   # the atari backend's runs without ROS (sugarl-atari)
    lines += ["## (d) Active-vision Atari: the SUGARL agents against a random view and a raster scan (`sugarl-atari`)", ""]
    folder = runs.parent / "atari"
    if not suite.evaluated(folder):
        lines += ["Not run (`sugarl-atari train --game boxing --method sugarl --steps 50000 --seed 0`, the same for "
                  "`random` and `raster`, then this).", ""]
        return
    table = suite.summary(folder, echo=False)
    target = doc.parent / doc.stem / "atari"
    target.mkdir(parents=True, exist_ok=True)
    for name in ("summary.json", "look.json"):   # by setting: those run elsewhere stay
        kept = json.loads((target / name).read_text()) if (target / name).exists() else {}
        (target / name).write_text(json.dumps({**kept, **json.loads((folder / name).read_text())}, indent=1))
    for setting, methods in table.items():
        games = sorted(next(iter(methods.values()))["games"])
        configs = [json.loads(p.read_text()) for g in games for m in methods
                   for p in (d / "config.json" for d in suite.seed_dirs(folder / g / setting / m)) if p.exists()]
        steps = sorted({c["steps"] for c in configs})
        first = configs[0]
        games_per_run = sorted({len(e["returns"]) for g in games for m in methods
                                for e in atari_evals(folder, g, setting, m)})
        agent = suite.family_title(first)
        lines += [f"### {setting}: {', '.join(games)}, fovea {first['env']['fovea']}"
                  f"{', periphery ' + str(first['env']['periphery']) if first['env']['periphery'] else ', no periphery'}, {agent}", "",
                  f"{'/'.join(f'{s:,}' for s in steps)} agent steps a run (the paper: 1,000,000), {suite.schedule_text(first)}; "
                  f"{'/'.join(str(n) for n in games_per_run)} greedy whole games at the end of each run (DQN-full-"
                  "normalised, the paper's: (score - random) / (dqn_full - random), dqn_full the IQM of the whole-frame "
                  "runs of this budget; human-normalised: (score - random) / (human - random)). " + PVM_NOTE[first.get("profile", "ours")],
                  "", "| method | " + " | ".join(f"{g} mean (per seed)" for g in games) +
                  " | DQN-full-normalised IQM [95% CI] | human-normalised IQM [95% CI] | KL from uniform |"
                  " in view: player/ball/opponent (per game) |"
                  " held-out inverse error / blind (end; per game) | training episode length, last 20% (per game) |",
                  "|---" * (len(games) + 7) + "|"]
        best = None
        for method, row in methods.items():
            cells, iqm, kl = suite.method_cells(row, games)
            per_game = []
            for g in games:   # per game: the blind guess's error depends on the game's action frequencies
                errors = []
                for updates in (d / "updates.csv" for d in suite.seed_dirs(folder / g / setting / method)):
                    if not updates.exists():
                        continue
                    shutil.copyfile(updates, target / f"{g}_{setting}_{method}_{updates.parent.name}_updates.csv")
                    rows = list(csv.DictReader(updates.open()))
                    # held out, or (the paper profile's one model) on its own samples; '': no inverse model
                    error = next((rows[-1][k] for k in ("inverse_heldout_error", "inverse_own_error")
                                  if rows and rows[-1].get(k) not in ("", None)), None)
                    if error is not None:
                        errors.append((float(error), float(rows[-1]["inverse_blind_error"])))
                per_game.append(f"{np.mean([e for e, _ in errors]):.3f} / {np.mean([b for _, b in errors]):.3f}"
                                if errors else "-")
            inverse = " ; ".join(per_game) if any(e != "-" for e in per_game) else "-"
            lengths = " / ".join(episode_length(folder / g / setting / method) for g in games)
            by_full = cell(row["dqn_normalised_iqm"], row["dqn_ci95"], 3) if "dqn_ci95" in row else "-"
            lines.append(f"| {method} | " + " | ".join(cells) + f" | {by_full} | {iqm} | {kl:.2f} | "
                         f"{suite.in_view_cell(row, games)} | {inverse} | {lengths} |")
        # the paper's measure where the dqn_full runs give it, else the human-normalised one
        point, interval, measure = ("dqn_normalised_iqm", "dqn_ci95", "DQN-full-normalised") \
            if any("dqn_ci95" in row for row in methods.values()) else ("human_normalised_iqm", "ci95", "human-normalised")
        for method, row in methods.items():
            if interval in row and (best is None or row[point] > methods[best][point]):
                best = method
        lines.append("")
        missing = next((row["dqn_missing"] for row in methods.values() if "dqn_missing" in row), {})
        lines += [f"No DQN-full-normalised score for {game}: {why}." for game, why in missing.items()] + ([""] if missing else [])
        if best is not None:
            others = [m for m in methods if m != best and interval in methods[m]]
            overlap = [m for m in others if methods[m][interval][1] >= methods[best][interval][0]]
            verdict = f"Best {measure} IQM: **{best}**" + (
                f"; its CI overlaps {', '.join(overlap)}'s: no method is shown better than another at this budget."
                if overlap else ", its CI clear of every other method's.")
            if not best.startswith("sugarl") and any(m.startswith("sugarl") for m in methods):
                verdict += f" A baseline ({best}) scored above {agent}."
            fewest = min(methods[m]["runs"] for m in methods if "runs" in methods[m])
            if fewest < 3:
                verdict += (f" With {fewest} seed{'s' if fewest != 1 else ''} a method, a bootstrap CI over runs is no "
                            "test (rliable's guidance: at least 3 runs, more for a claim).")
            lines += [verdict, ""]
        for g in games:
            gaze = folder / g / setting / "gaze.png"
            if gaze.exists():
                shutil.copyfile(gaze, target / f"{g}_{setting}_gaze.png")
                lines += [f"![where each method looked in {g}](results/atari/{g}_{setting}_gaze.png)", ""]
    looks = json.loads((folder / "look.json").read_text())   # the 2D learning-to-look diagnostic
    drawn = {(s, g) for s, methods in table.items() for g in next(iter(methods.values()))["games"]}   # with a score table
    for setting, games in looks.items():   # each setting's table, then its gaze maps (one subsection)
        lines += suite.look_lines({setting: games})
        for g in games:
            if (folder / g / setting / "gaze.png").exists() and (setting, g) not in drawn:
                shutil.copyfile(folder / g / setting / "gaze.png", target / f"{g}_{setting}_gaze.png")
                lines += [f"![where the look runs looked in {g}](results/atari/{g}_{setting}_gaze.png)", ""]


def episode_length(method_dir: Path) -> str:
    """The mean length of a method's training episodes (a lost life ends one) over the last 20% of each
    finished run's steps (its eval.json there, as the table's scores), over its seeds: where a lost life ends
    the episode, SUGARL's never-positive r_sugarl pays for short ones ('-' without a finished run)."""
    means = []
    for path in (d / "episodes.csv" for d in backends.suite("atari").seed_dirs(method_dir)):
        if not (path.exists() and (path.parent / "eval.json").exists()):
            continue
        rows = [(int(float(r["step"])), int(float(r["length"]))) for r in csv.DictReader(path.open())]
        if rows:
            late = [n for step, n in rows if step >= 0.8 * rows[-1][0]]
            means.append(np.mean(late))
    return f"{np.mean(means):.1f}" if means else "-"


def atari_evals(folder: Path, game: str, setting: str, method: str) -> list[dict]:
    return [json.loads((d / "eval.json").read_text()) for d in backends.suite("atari").seed_dirs(folder / game / setting / method)
            if (d / "eval.json").exists()]


def keep_sources(runs: Path, doc: Path) -> None:
    """Copy each experiment's metrics files and plots into doc's folder (docs/results/<name>/)."""
    for name in EXPERIMENTS:
        folder = runs / name
        if not (folder / "eval" / "metrics.json").exists():
            continue
        target = doc.parent / doc.stem / name
        target.mkdir(parents=True, exist_ok=True)
        for src, dst in [(folder / "eval" / "metrics.json", "metrics.json"), (folder / "summary.json", "summary.json"),
                         (folder / "eval" / "gaze.png", "gaze.png")]:
            if src.exists():
                shutil.copyfile(src, target / dst)
        for seed_dir in sorted(folder.glob("seed_*")):
            for src in ("updates.csv", "episodes.csv", "learning_curves.png"):
                path = seed_dir / "checkpoints" / "metrics" / src
                if path.exists():
                    shutil.copyfile(path, target / f"{seed_dir.name}_{src}")


def sections_of(text: str) -> dict[str, list[str]]:
    """A generated document's sections by their `## ` heading line, each as its lines (heading first)."""
    found: dict[str, list[str]] = {}
    current: list[str] | None = None
    for line in text.split("\n"):
        if line.startswith("## "):
            current = found.setdefault(line, [])
        if current is not None:
            current.append(line)
    return found


def subsection_key(heading: str) -> tuple[str, str]:
    """What a `### ` subsection of section (d) shows: ("look" or "table", the setting id it names), so a setting's
    table replaces its own whatever its games; a heading from before setting ids were named (`### boxing,
    breakout, fovea 50, no periphery`: the project's profile, absolute cells, SUGARL-DQN) by the id it had."""
    named = re.match(r"### (Learning to look, )?(\w+): ", heading)
    if named:
        return ("look" if named.group(1) else "table", named.group(2))
    old = re.match(r"### [^:]*?, fovea (\d+)(?:, periphery (\d+))?", heading)
    if old:
        return "table", f"fovea{old.group(1)}" + (f"_p{old.group(2)}" if old.group(2) else "")
    return "other", heading


def subsections_of(section: list[str]) -> dict[tuple[str, str], list[str]]:
    """A section's `### ` subsections by `subsection_key`, each as its lines (heading first)."""
    found: dict[tuple[str, str], list[str]] = {}
    current: list[str] | None = None
    for line in section:
        if line.startswith("### "):
            current = found.setdefault(subsection_key(line), [])
        if current is not None:
            current.append(line)
    return found


def write(runs: Path = RUNS, doc: Path = DOC) -> Path:
    """Generate `doc` from the runs in `runs`. A section none of whose experiments is in `runs` (a fresh
    clone has no runs/) keeps its text from the existing `doc`, as generated from those runs' files (kept
    in docs/results/): regenerating one section does not need every experiment rerun. In section (d) the
    same holds per setting (a `### ` table whose runs are not in runs/atari is kept)."""
    lines = ["# Results", "", "Generated by `python -m sugarl_ros.tools.results` from the metrics files of `runs/results/`, "
             "copied into `docs/results/` (do not edit by hand; a section whose runs are not in `runs/results/` is kept "
             "as it was generated from them). Hardware of the runs: "
             f"{os.cpu_count()} CPU cores ({platform.processor() or platform.machine()}), "
             "no GPU, unless a section says otherwise.", ""]
    previous = sections_of(doc.read_text()) if doc.exists() else {}
    for section, names in ((look_section, LOOK_RUNS), (lift_section, LIFT_RUNS), (paper_section, ("paper_lift",))):
        part: list[str] = []
        section(part, runs, doc)
        if part[0] in previous and all(_load(runs, name) is None for name in names):
            part = previous[part[0]]
        lines += part
    part = []
    atari_section(part, runs, doc)
    before = next((v for k, v in previous.items() if k.startswith("## (d)")), None)
    if before is not None:   # each setting whose runs are not in runs/atari keeps its table
        made = set(subsections_of(part))
        kept = [lines_ for key, lines_ in subsections_of(before).items() if key not in made]
        if not backends.suite("atari").evaluated(runs.parent / "atari"):
            part = part[:2]
        part += [line for block in kept for line in block]
    lines += part
    doc.parent.mkdir(parents=True, exist_ok=True)
    doc.write_text("\n".join(lines))
    keep_sources(runs, doc)
    return doc


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--run", choices=list(EXPERIMENTS), action="append", default=[], help="train and evaluate first")
    parser.add_argument("--seeds", type=int, nargs="+", help="override the experiment's seeds")
    args = parser.parse_args(argv)
    for name in args.run:
        run(name, args.seeds)
    print(f"wrote {write()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
