"""`sugarl-bag info BAG | check BAG_OR_DIR [...] | score BAG_OR_DIR [...] --checkpoint agent.pt`: `ros2 bag
info` without the ros2 CLI, whether the trainer would train on a bag, and what each view was worth.

- `info BAG`: what `ros2 bag info` prints, read by rosbags: files, size, storage, compression, ROS
  distro, duration, start and end, messages, and per topic its type, count and serialisation format.
  An unfinished bag (in `in_progress/`, no metadata.yaml yet) is said to be one.
- `check BAG_OR_DIR ...`: the trainer's own validation (`ingest.trainable`, the function
  `TrainerCore.scan` calls), bag by bag in the trainer's order (a directory: its finished bags). As in
  the trainer, the first good bag sets the image size and the motor action size the others must fit,
  unless `--checkpoint agent.pt` sets them (a resumed trainer); `--config` (a trainer params file or
  a launch config with a `trainer` node) gives the agent's family, backend, PVM mode and
  `inverse_stabilise`, which decide whether depth, pose and camera_info are needed. Without either,
  the bags' own description (the backend and the settings that made them, sim/description) says what
  they must fit, so an Atari bag checks as such; a bag of another game or view is named by what it is. Prints `ok` with the episodes and
  transitions (and what the trainer would note, e.g. a dropped incomplete last set) or `SKIP` with the
  reason.
- `score BAG_OR_DIR ... --checkpoint agent.pt`: r_sugarl of every step of the bags, as the
  checkpoint's trainer computes it in an update (held out: each transition scored by the inverse
  model of the other fold, the one that never trained on it), written as a bag of its own
  (`<group>/sugarl/r_sugarl`, std_msgs/Float64, logged at the stamp of step t+1, where the step's env
  reward is), by default `<checkpoint dir>/views/<group>/<bag name>.update_<N>` (outside the trainer's
  bag_dirs). Opened in Foxglove together with the recorded bag, `docs/foxglove_layout.json` plots it
  beside the images: how much each view told the inverse model about the arm's motion. The folds
  are those of the trainer (keyed by the bag's group folder and episode): score the bags where the
  trainer read them, or a copy in a folder of the same name, for the held-out model to be the one
  that never trained on them. With `inverse_input: shared_features` the features come from
  random-shifted windows as in an update, so a score varies a little between runs.

Exit code: 0 when every bag is fine, 1 when a bag would be skipped (or cannot be read for `info`),
2 for a bad command line, config or checkpoint.

    sugarl-bag info runs/collect/bags/actor_0/bag_0000
    sugarl-bag check runs/collect/bags/actor_0 --config configs/collect.yaml
    sugarl-bag score runs/train/bags/actor_0/bag_0003 --checkpoint runs/train/checkpoints/agent.pt
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import yaml

from sugarl_ros.core.bags import IN_PROGRESS, BagError, bags_under
from sugarl_ros.core.ingest import Fit, read_description, trainable

USAGE_ERROR = 2


def human_size(n: int) -> str:
    if n < 1024:
        return f"{n} B"
    for unit in ("KiB", "MiB", "GiB"):
        n /= 1024
        if n < 1024 or unit == "GiB":
            break
    return f"{n:.1f} {unit}"


def _time(ns: int) -> str:
    seconds, rest = divmod(ns, 1_000_000_000)
    return f"{time.strftime('%b %d %Y %H:%M:%S', time.gmtime(seconds))}.{rest:09d} ({seconds}.{rest:09d})"


def info(path: Path) -> str:
    """`ros2 bag info`'s table of a bag; BagError names the bag and why it cannot be read."""
    from rosbags.rosbag2 import Reader

    metadata = path / "metadata.yaml"
    if not metadata.is_file():
        unfinished = path.parent.name == IN_PROGRESS
        raise BagError(f"bag {path}: no metadata.yaml" + (": an unfinished bag (the recorder salvages it when it starts "
                                                          "again)" if unfinished else ": not a rosbag2 bag"))
    try:
        meta = yaml.safe_load(metadata.read_text())["rosbag2_bagfile_information"]
        with Reader(path) as reader:
            files = [path / f for f in meta.get("relative_file_paths", [])]
            compression = reader.compression_format or "none"
            lines = [f"Files:             {', '.join(f.name for f in files)}",
                     f"Bag size:          {human_size(sum(f.stat().st_size for f in files if f.exists()))}",
                     f"Storage id:        {meta.get('storage_identifier', '?')}",
                     f"ROS Distro:        {reader.ros_distro or '?'}",
                     f"Compression:       {compression}" + (f" ({reader.compression_mode})" if compression != "none" else ""),
                     f"Duration:          {reader.duration / 1e9:.9f}s",
                     f"Start:             {_time(reader.start_time)}" if reader.message_count else "Start:             -",
                     f"End:               {_time(reader.end_time)}" if reader.message_count else "End:               -",
                     f"Messages:          {reader.message_count}",
                     "Topic information:"]
            for c in sorted(reader.connections, key=lambda c: c.topic):
                lines.append(f"  Topic: {c.topic} | Type: {c.msgtype} | Count: {c.msgcount} | "
                             f"Serialization Format: {c.ext.serialization_format}")
    except BagError:
        raise
    except Exception as exc:   # rosbags' reader errors and a damaged metadata.yaml: the bag is unreadable
        raise BagError(f"bag {path}: unreadable ({type(exc).__name__}: {exc})") from exc
    return "\n".join(lines)


def bags_of(paths: list[Path]) -> list[Path]:
    """The bags named, a directory's finished bags in its place, in the trainer's order (by name)."""
    return bags_under(paths, named=True)[0]


def described(paths: list[Path]) -> dict | None:
    """The description (sim/description: the backend and its settings) of the first finished bag under
    `paths` that has one; None when none has (bags of other tools, or of a recorder before it was recorded)."""
    for bag in bags_of(paths):
        try:
            found = read_description(bag)
        except BagError:
            continue
        if found is not None:
            return found
    return None


def agent_fit(config: Path | None, checkpoint: Path | None, paths: list[Path] = ()) -> Fit:
    """What the bags must fit: the trainer's (`trainer.bag_fit`, from a trainer params file or a launch
    config's trainer, of any agent family and backend), sizes from a checkpoint of any family; with
    neither, the backend and settings the bags under `paths` say made them (their sim/description, with
    the agent family of that backend), else the trainer's defaults."""
    from sugarl_ros.core.params import from_parameters, parameters
    from sugarl_ros.core.trainer import TrainerConfig, bag_fit

    cfg = TrainerConfig()
    description = described(list(paths)) if config is None and checkpoint is None else None
    if description is not None:
        from sugarl_ros.core.agents import family_for

        cfg = from_parameters(TrainerConfig, {**description["parameters"], "backend": description["backend"],
                                              "agent_family": family_for(description["backend"]).name})
    if config is not None:
        raw = yaml.safe_load(config.read_text())
        if isinstance(raw, dict) and "nodes" in raw:   # a launch config, read as sugarl-launch reads it: its trainer's
            from sugarl_ros.core.launch_config import load, parameters_of

            values = parameters_of(load(str(config), [])[1], "trainer")
            if values is None:
                raise ValueError(f"{config}: a launch config without a trainer node")
        elif isinstance(raw, dict) and len(raw) == 1 and "ros__parameters" in next(iter(raw.values())):
            values = next(iter(raw.values()))["ros__parameters"]
        else:
            raise ValueError(f"{config}: neither a launch config nor a params file (node: ros__parameters: ...)")
        known = {p.name for p in parameters(TrainerConfig)}
        cfg = from_parameters(TrainerConfig, {k: v for k, v in values.items() if k in known})
    if checkpoint is None:
        return bag_fit(cfg)
    from sugarl_ros.core.agents import family_of_checkpoint

    family = family_of_checkpoint(checkpoint)   # CheckpointError (a ValueError) names the file and the reason
    agent = family.load(checkpoint, "cpu")
    return family.fit(agent.cfg, family.spaces_of(agent))


def check(paths: list[Path], fit: Fit, out=None) -> int:
    """Print each bag's verdict as the trainer would reach it (to `out`, default stdout); the number of
    bags it would skip."""
    out = out or sys.stdout
    skipped = 0
    bags = bags_of(paths)
    if not bags:
        print(f"no finished bag in {', '.join(map(str, paths))} or in any folder below", file=out)
        return 1
    for bag in bags:
        try:
            episodes, fit = trainable(bag, fit)
        except BagError as exc:
            skipped += 1
            print(f"SKIP {bag}: {str(exc).removeprefix(f'bag {bag}: ')}", file=out)
            continue
        print(f"ok   {bag}: {len(episodes.episodes)} episodes, {episodes.transitions} transitions, "
              f"images {fit.frame_shape[1]}x{fit.frame_shape[0]}, motor actions of {fit.motor_dim}", file=out)
        for note in episodes.notes:
            print(f"     note: {note}", file=out)
    waiting = bags_under(paths, named=True)[1]
    for bag in waiting:
        print(f"wait {bag}: unfinished (being written, or left by a killed recorder that salvages it when it starts)",
              file=out)
    print(f"{len(bags) - skipped} of {len(bags)} bags would be trained on"
          + (f"; {len(waiting)} unfinished wait" if waiting else ""), file=out)
    return skipped


SCORE_TOPIC = "sugarl/r_sugarl"   # under the bag's group namespace


def score(bag: Path, family, agent, out: Path) -> tuple[Path, int]:
    """Write the r_sugarl of every scorable step of `bag` (see the module docstring) to the bag `out`;
    returns it and the number of steps scored. BagError when the trainer would skip the bag; NoViewScore
    when the agent's family scores no views."""
    from rosbags.typesys.stores.ros2_jazzy import std_msgs__msg__Float64 as Float64

    from sugarl_ros.core.bags import BagWriter, typestore

    episodes, _ = trainable(bag, family.fit(agent.cfg, family.spaces_of(agent)))
    scored = family.score_views(agent, episodes)
    topic = f"{group_namespace(bag)}{SCORE_TOPIC}"
    store = typestore()
    with BagWriter(out, {topic: "std_msgs/msg/Float64"}) as writer:
        for stamp, value in scored:
            writer.write(topic, stamp, store.serialize_cdr(Float64(data=float(value)), "std_msgs/msg/Float64"))
    return out, len(scored)


def group_namespace(bag: Path) -> str:
    """The namespace of a (validated) bag's streams: '/actor_0/', or '/' for a bag without one."""
    from rosbags.highlevel import AnyReader

    from sugarl_ros.core.bags import typestore

    with AnyReader([bag], default_typestore=typestore()) as reader:
        topic = next(c.topic for c in reader.connections if c.topic.endswith("sim/step_info"))
    return topic[: -len("sim/step_info")] or "/"


def score_main(paths: list[Path], checkpoint: Path, out: Path | None) -> int:
    from sugarl_ros.core.agents import family_of_checkpoint
    from sugarl_ros.core.agents.base import NoViewScore
    from sugarl_ros.core.checkpoints import CheckpointError

    try:
        family = family_of_checkpoint(checkpoint)
        agent = family.load(checkpoint, "cpu")
    except CheckpointError as exc:
        print(f"sugarl-bag: {exc}", file=sys.stderr)
        return USAGE_ERROR
    failed = 0
    for bag in bags_of(paths):
        target = (out or checkpoint.parent / "views") / bag.parent.name / f"{bag.name}.update_{agent.updates}"
        try:
            written, steps = score(bag, family, agent, target)
        except NoViewScore as exc:
            print(f"sugarl-bag: {exc}", file=sys.stderr)
            return USAGE_ERROR
        except BagError as exc:
            failed += 1
            print(f"SKIP {bag}: {str(exc).removeprefix(f'bag {bag}: ')}")
            continue
        print(f"ok   {bag}: r_sugarl of {steps} steps (checkpoint at update {agent.updates}) in {written}")
    return 1 if failed else 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="sugarl-bag", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p_info = sub.add_parser("info", help="topics, types, counts, duration, storage, compression, size")
    p_info.add_argument("bag", type=Path)
    p_check = sub.add_parser("check", help="would the trainer train on these bags? (its own validation)")
    p_check.add_argument("bags", type=Path, nargs="+", help="bags, or directories of finished bags")
    p_check.add_argument("--config", type=Path, help="trainer params file or launch config (the agent's PVM mode)")
    p_check.add_argument("--checkpoint", type=Path, help="agent.pt whose image and action sizes the bags must fit")
    p_score = sub.add_parser("score", help="r_sugarl of every step, held out, as a bag (for Foxglove)")
    p_score.add_argument("bags", type=Path, nargs="+", help="bags, or directories of finished bags")
    p_score.add_argument("--checkpoint", type=Path, required=True, help="the trainer's agent.pt")
    p_score.add_argument("--out", type=Path, help="folder of the score bags, one folder per group (default: <checkpoint dir>/views)")
    args = parser.parse_args(argv)
    if args.command == "info":
        try:
            print(info(args.bag))
        except BagError as exc:
            print(f"sugarl-bag: {exc}", file=sys.stderr)
            return 1
        return 0
    if args.command == "score":
        return score_main(args.bags, args.checkpoint, args.out)
    try:
        fit = agent_fit(args.config, args.checkpoint, args.bags)
    except (OSError, ValueError, yaml.YAMLError) as exc:
        print(f"sugarl-bag: {exc}", file=sys.stderr)
        return USAGE_ERROR
    return 1 if check(args.bags, fit) else 0


if __name__ == "__main__":
    sys.exit(main())
