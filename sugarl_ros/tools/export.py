"""`sugarl-export minari BAG_DIR [...] --name NAME`: the episodes the trainer would learn from, as a Minari dataset.

Every bag is read and checked by the trainer's own code (`ingest.trainable`, as `sugarl-bag check`):
a bag the trainer would skip is skipped here too, with its reason, and the episodes are exactly the
ones it would put in its replay. Each episode of N+1 observations becomes a Minari episode of N steps
in the robosuite backend's spaces (`sim_bridge.env.ActiveCameraEnv`; bags of a backend with discrete
actions, such as atari's, are refused: a Minari Box action space cannot hold them):

- observations: a Dict of `rgb` (HxWx3 uint8) and `pose` (4x4 world_from_optical of the camera), and
  `depth` (HxW float32, metres) with `--depth`;
- actions: Box(-1, 1, motor + 5): the motor action and the 5 sensory (camera) values *as
  applied* (what the step info of step t+1 says was done, as the trainer takes them);
- rewards, terminations, truncations: from the step info of step t+1. An episode cut by the end of a
  recording (neither terminated nor truncated at its last step) is marked truncated there, the
  gymnasium convention for an episode that did not end by itself;
- infos: `success` and `stamp_ns` (the sim time of each observation), per observation.

Episodes without a step (one observation) carry nothing to learn and are left out (said).
The dataset is written with Minari's `create_dataset_from_buffers` (HDF5, its images as PNG: see
`lossless_images`) under `MINARI_DATASETS_PATH` (default `~/.minari/datasets`);
`minari.load_dataset(NAME)` reads it back.

    sugarl-export minari runs/collect/bags/actor_0 --name sugarl/lift-random-v0
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import sys
import warnings
from pathlib import Path

import numpy as np

from sugarl_ros.core.bags import BagError
from sugarl_ros.core.ingest import Episodes, Fit, trainable
from sugarl_ros.tools.bag import agent_fit, bags_of


def spaces(read: list[Episodes], depth: bool):
    """The env's observation space (rgb, pose, and depth if asked) and action space (the motor, then the
    sensory values as the step infos hold them: the 5-DoF camera's 5), at the bags' sizes."""
    import gymnasium as gym

    first = next(o for e in read for ep in e.episodes for o in ep[1:])
    h, w, c = first.rgb.shape
    observation = {"rgb": gym.spaces.Box(0, 255, (h, w, c), np.uint8),
                   "pose": gym.spaces.Box(-np.inf, np.inf, (4, 4), np.float64)}
    if depth:
        observation["depth"] = gym.spaces.Box(0.0, np.inf, (h, w), np.float32)
    return gym.spaces.Dict(observation), gym.spaces.Box(-1.0, 1.0, (first.motor.size + first.sensory.size,), np.float32)


@contextlib.contextmanager
def lossless_images():
    """Minari 0.5.3 writes every uint8 image as a JPEG of quality 75, which is lossy (recorded 84x84 frames
    came back up to 111 levels off). Its reader decodes them with PIL's `Image.open`, which reads PNG as
    well: while exporting, it writes PNG (lossless; any Minari reader loads it unchanged)."""
    from minari.dataset._storages import hdf5_storage
    from PIL import Image

    def png(frame: np.ndarray) -> np.ndarray:
        buffer = io.BytesIO()
        Image.fromarray(frame).save(buffer, format="PNG")
        return np.frombuffer(buffer.getvalue(), dtype=np.uint8).flatten()

    original, hdf5_storage.encode_frame = hdf5_storage.encode_frame, png
    try:
        yield
    finally:
        hdf5_storage.encode_frame = original


def episode_buffers(read: list[Episodes], depth: bool, first_id: int = 0) -> tuple[list, list[str]]:
    """Minari EpisodeBuffers of the bags' episodes (one step per transition), and what was left out or changed."""
    from minari.data_collector import EpisodeBuffer

    buffers, notes = [], []
    for episodes in read:
        for episode in episodes.episodes:
            name = f"{episodes.bag} episode {episode[0].episode}"
            if len(episode) < 2:
                notes.append(f"{name}: a single observation, no step: left out")
                continue
            observations = {"rgb": np.stack([o.rgb for o in episode]), "pose": np.stack([o.pose for o in episode])}
            if depth:
                observations["depth"] = np.stack([o.depth for o in episode])
            after = episode[1:]
            truncations = np.array([o.truncated for o in after])
            terminations = np.array([o.terminated for o in after])
            if not (terminations[-1] or truncations[-1]):
                truncations[-1] = True
                notes.append(f"{name}: ends with the recording at step {episode[-1].step}: marked truncated there")
            buffers.append(EpisodeBuffer(
                id=first_id + len(buffers), observations=observations,
                actions=np.stack([np.concatenate([o.motor, o.sensory]).astype(np.float32) for o in after]),
                rewards=np.array([o.reward for o in after], np.float64), terminations=terminations, truncations=truncations,
                infos={"success": np.array([o.success for o in episode]), "stamp_ns": np.array([o.stamp for o in episode], np.int64)}))
    return buffers, notes


def export_minari(bag_paths: list[Path], name: str, fit: Fit, depth: bool = False, log=print, description: str = ""):
    """Write the Minari dataset `name` of the episodes the trainer would take from these bags; returns it."""
    import minari

    if fit.motor_actions is not None or fit.view is not None:
        raise BagError("these bags hold discrete actions (a game's motor action and a foveal view's option): "
                       "sugarl-export minari writes continuous (Box) actions only")
    read, skipped = [], 0
    if depth:   # depth is read (and checked: of the image's size, with pose and camera_info) as for the reproject PVM
        fit = dataclasses.replace(fit, geometry=True)
    for bag in bags_of(bag_paths):
        try:
            episodes, fit = trainable(bag, fit)
        except BagError as exc:
            skipped += 1
            log(f"skipped (the trainer would skip it too{' with --depth' if depth else ''}): {exc}")
            continue
        if any(o.pose is None for e in episodes.episodes for o in e):
            skipped += 1
            log(f"skipped: bag {bag}: the dataset's observations hold the camera pose; some have no camera/pose")
            continue
        read.append(episodes)
    if not read:
        raise BagError(f"no bag in {', '.join(map(str, bag_paths))} the trainer would train on ({skipped} skipped)")
    buffers, notes = episode_buffers(read, depth)
    for note in notes:
        log(note)
    if not buffers:
        raise BagError(f"no episode in {', '.join(map(str, bag_paths))} has a step (every one is a single observation)")
    observation_space, action_space = spaces(read, depth)
    with warnings.catch_warnings(), lossless_images():   # no reminders of metadata (author, code link, env spec)
        warnings.simplefilter("ignore", UserWarning)
        dataset = minari.create_dataset_from_buffers(
            name, buffers, observation_space=observation_space, action_space=action_space,
            algorithm_name="sugarl_ros recording", data_format="hdf5",
            description=description or f"{len(buffers)} episodes from {len(read)} bags recorded by sugarl_ros "
                                       f"({', '.join(sorted({str(e.bag.parent) for e in read}))})")
    log(f"wrote Minari dataset {name}: {dataset.total_episodes} episodes, {dataset.total_steps} steps "
        f"({skipped} bags skipped)")
    return dataset


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="sugarl-export", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="format", required=True)
    p = sub.add_parser("minari", help="a Minari dataset (minari.load_dataset(NAME))")
    p.add_argument("bags", type=Path, nargs="+", help="bags, or directories of finished bags")
    p.add_argument("--name", required=True, help="dataset id: (namespace/)(env_name/)dataset_name-vN")
    p.add_argument("--depth", action="store_true", help="also export camera/depth")
    p.add_argument("--config", type=Path, help="trainer params file or launch config (the agent's PVM mode)")
    p.add_argument("--checkpoint", type=Path, help="agent.pt whose image and action sizes the bags must fit")
    args = parser.parse_args(argv)
    try:
        fit = agent_fit(args.config, args.checkpoint, args.bags)
        export_minari(args.bags, args.name, fit, args.depth)
    except BagError as exc:
        print(f"sugarl-export: {exc}", file=sys.stderr)
        return 1
    except (OSError, ValueError) as exc:   # a bad config or checkpoint, a dataset that exists already
        print(f"sugarl-export: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
