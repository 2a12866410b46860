"""`sugarl-eval CHECKPOINT [CHECKPOINT ...]`: how a trained agent acts and where it looks, against the
baseline views of the backend it was trained on.

The checkpoint says its agent family (its format) and its backend; the backend's evaluation runs each
checkpoint's motor policy with each evaluation view (`--views`, by id; the backend's own list by default)
and writes `metrics.json` and `gaze.png` into `--out`:

- robosuite (`sim_bridge.backends.robosuite_eval`): the checkpoint's camera (`learned`) against a
  `random` camera, the `fixed` start view and a `raster` sweep, from Robosuite's `sideview` and a
  `look_away` start (turned `--look-away-deg` from it): return, success, and how often the gripper, the
  arm and the task's objects were in view (from a segmentation render), each with the interquartile
  mean over every checkpoint's episodes and a stratified-bootstrap 95% CI (rliable); where the optical
  axis met the table; TensorBoard events beside them. `--config` gives the camera limits it was trained with.
- atari (`sim_bridge.backends.atari_runs`): greedy whole games with the checkpoint's sensory head
  (`learned`) and the random, raster and static views: returns, human-normalised IQM over the
  checkpoints (runs) with a 95% CI over them,
  the option histogram and its KL from uniform; `--config` gives the periphery it was trained with.

Several checkpoints (one per training seed) are pooled into each row.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sugarl_ros.core import backends
from sugarl_ros.core.agents import family_of_checkpoint
from sugarl_ros.core.checkpoints import CheckpointError, load_state


def backend_of(checkpoint: str) -> str:
    """The backend a checkpoint was trained on (its record; older ones: their family's own)."""
    family = family_of_checkpoint(checkpoint)
    return load_state(checkpoint).get("backend", family.default_backend)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="sugarl-eval", description=__doc__.split("\n")[0])
    parser.add_argument("checkpoint", nargs="+", help="agent checkpoints, one per training seed (e.g. runs/train/checkpoints/agent.pt)")
    parser.add_argument("--out", help="folder for metrics.json, gaze.png and tensorboard/ (default: eval/ beside the "
                        "first checkpoint's folder, e.g. runs/train/eval for runs/train/checkpoints/agent.pt: inside "
                        "the run, where `tensorboard --logdir runs/` finds it)")
    parser.add_argument("--views", nargs="+", help="the evaluation views by id (default: every one of the backend's: "
                        + "; ".join(f"{name}: {', '.join(backends.backend(name).eval_views)}" for name in backends.BACKENDS) + ")")
    parser.add_argument("--episodes", type=int, default=5, help="episodes (games) per checkpoint, view and start view")
    parser.add_argument("--seed", type=int, default=1000, help="seed of the first episode (then +1 each)")
    parser.add_argument("--config", type=Path, help="the launch config the checkpoints were trained with: its bridge's "
                        "settings the evaluation takes (robosuite: camera_* and render_*; atari: atari_periphery)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="the --set overrides the config was launched with")
    parser.add_argument("--horizon", type=int, default=500, help="robosuite: simulator control steps per episode")
    parser.add_argument("--look-away-deg", type=float, default=60.0, help="robosuite: yaw of the look-away start view from sideview")
    parser.add_argument("--min-fraction", type=float, default=0.0015,
                        help="robosuite: fraction of the image a part must cover to count as in view (0.0015: ~11 px at 84x84)")
    parser.add_argument("--workers", type=int, default=0, help="robosuite: processes evaluating (checkpoint, start view) "
                        "pairs side by side (0: one per CPU core; 1: none); the metrics do not depend on it")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error("--episodes must be >= 1")
    try:
        name = backend_of(args.checkpoint[0])
        spec = backends.backend(name)
    except (CheckpointError, ValueError) as exc:
        print(f"sugarl-eval: {exc}", file=sys.stderr)
        return 2
    unknown = sorted(set(args.views or ()) - set(spec.eval_views))
    if unknown:
        print(f"sugarl-eval: views {unknown} are not evaluation views of backend {name} ({', '.join(spec.eval_views)})",
              file=sys.stderr)
        return 2
    args.out = args.out or str(Path(args.checkpoint[0]).resolve().parent.parent / "eval")
    return backends.runtime(name).evaluation(args.checkpoint, args)


def run(checkpoints: list[str], out: Path, **options) -> dict:
    """sugarl-eval from Python: `options` are its long options (episodes=3, horizon=200, config=..., set=[...]);
    returns metrics.json's report. RuntimeError when the evaluation fails (its reason went to stderr)."""
    argv = [*map(str, checkpoints), "--out", str(out)]
    for key, value in options.items():
        if value is None:
            continue
        flag = f"--{key.replace('_', '-')}"
        if key == "set":   # --set is appended: one flag per override
            for item in value if isinstance(value, list) else [value]:
                argv += [flag, str(item)]
        else:              # the other list options take their values after one flag
            argv += [flag, *map(str, value if isinstance(value, list) else [value])]
    code = main(argv)
    if code:
        raise RuntimeError(f"sugarl-eval {' '.join(argv)} failed (exit code {code})")
    import json

    return json.loads((Path(out) / "metrics.json").read_text())


if __name__ == "__main__":
    sys.exit(main())
