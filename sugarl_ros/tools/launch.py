"""`sugarl-launch CONFIG.yaml`: start the node processes of a config, as `ros2 launch` would.

- Each node is a process in its own process group, its parameters passed as a params file; its
  output lines are printed prefixed with its name (`[actor_0/policy_node] ...`) and kept in
  `runs/<name>/logs/<group>.<node>.log`.
- `respawn`, `respawn_delay`, `respawn_max_retries` restart a node that exits; a `required` node's
  exit ends the launch.
- Ctrl-C or SIGTERM: SIGINT to every node but the recorders, then to the recorders once the others
  have ended (at most 5 s later), so that a bag holds every step the others made; SIGTERM to those
  still running 5 s after the recorders' SIGINT (so at most 10 s after the first), SIGKILL 5 s after
  that; the launcher returns only once every process is gone.
- Nodes that name the same `container` run in one process per group (ROS 2 composition,
  `sugarl_ros.ros.container`): the messages between them are handed over inside the process, without
  waking another. That process is required if one of them is, respawns only if all of them do (after
  the longest delay, within the fewest retries; the launcher says when this overrules a node's own
  setting), and is labelled and logged by the container's name. A node that ends its process (the
  recorder after max_episodes, a finished trainer) ends its container's other nodes with it.
- `actors: N` starts the actor nodes N times, under namespaces actor_0 .. actor_{N-1}, each group
  on its own bridge's clock (/clock remapped into the group) and with seed = seed + k.
  `--only actors|learner` starts one role, so one config serves one machine or several.
- `shared:` parameters go to every node that declares them (a node's own value wins); `--set
  key=value` overrides a config value (YAML value; `shared.KEY` reaches every node that declares KEY,
  `nodes.NAME.parameters.KEY` one node's parameter).
- The run directory `runs/<name>/` gets the resolved config, each node's params file and log, and
  `pids.json` (the process ids, kept current). A launch starts a fresh run: a previous run in that
  directory is kept as `runs/<name>.1` (the first free `.N`), so that its bags and checkpoint are not
  silently continued. `--resume` continues the run there instead (the trainer resumes from its
  checkpoint, the bags stay). A launch still running there (its lock in `launches/`) is joined by a
  launch of the other role (`--only learner`, then `--only actors`, on one machine) and refused to
  any other (exit 2). The launcher's first line says which.

Exit code: 0 when every node that ended by itself ended with 0 (or the launch was stopped by a
signal and every node then shut down cleanly), the exit code of a failed required node, 1 for any
other failure, 2 for a bad config or command line.
"""
from __future__ import annotations

import argparse
import dataclasses
import signal
import sys

import yaml

# the library behind the launcher, and the names it has always had here (users import them from this module)
from sugarl_ros.core.launch_config import (BAD_CONFIG, EXECUTABLES, ROLES, ConfigError, LaunchConfig, NodeSpec,  # noqa: F401
                                           apply_override, container_spec, load, parse_config)
from sugarl_ros.core.runs import RunInUse, holds_run, set_aside, start_or_resume  # noqa: F401
from sugarl_ros.core.supervisor import (LAUNCHES, ONLY, SIGINT_GRACE, SIGTERM_GRACE, Launcher, LaunchLock, Process,  # noqa: F401
                                        live_launches)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="sugarl-launch", description=__doc__.split("\n")[0])
    parser.add_argument("config", help="launch config YAML (e.g. configs/collect.yaml)")
    parser.add_argument("--only", choices=("actors", "learner"), help="start only the nodes of one role")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a config value, e.g. actors=2 or nodes.recorder.parameters.max_episodes=5")
    parser.add_argument("--resume", action="store_true",
                        help="continue the run in runs/<name>/ (default: a fresh run, the previous one kept as runs/<name>.1)")
    args = parser.parse_args(argv)
    try:
        raw, cfg = load(args.config, args.set)
    except ConfigError as exc:
        print(f"sugarl-launch: {exc}", file=sys.stderr)
        return BAD_CONFIG
    launcher = Launcher(cfg, args.only)
    if args.only and not any(spec.role == ONLY[args.only] for spec in cfg.nodes):   # before anything is moved
        launcher.say(f"nothing to start (--only {args.only})")
        return BAD_CONFIG
    try:
        launcher.say(start_or_resume(launcher.run_dir, args.resume, only=args.only))
    except RunInUse as exc:
        print(f"sugarl-launch: {exc}", file=sys.stderr)
        return BAD_CONFIG
    except OSError as exc:
        print(f"sugarl-launch: cannot prepare the run directory {launcher.run_dir}: {exc}", file=sys.stderr)
        return BAD_CONFIG
    launcher.run_dir.mkdir(parents=True, exist_ok=True)
    resolved = dict(raw, nodes=[dataclasses.asdict(n) for n in cfg.nodes], actors=cfg.actors, seed=cfg.seed)
    (launcher.run_dir / "config.yaml").write_text(
        f"# resolved from {args.config}" + "".join(f" --set {s}" for s in args.set) + "\n" + yaml.safe_dump(resolved, sort_keys=False))
    signal.signal(signal.SIGINT, launcher.request_stop)
    signal.signal(signal.SIGTERM, launcher.request_stop)
    with LaunchLock(launcher.run_dir, args.only):
        return launcher.run()


if __name__ == "__main__":
    sys.exit(main())
