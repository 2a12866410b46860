"""From a bag's raw streams to the replay's transitions (pure: rosbags, no rclpy).

A bag (recorded by this stack, written by another tool, or on a robot) must hold DESIGN.md's
streams under any one namespace, `sim/step_info` and `camera/image_raw` at least. Its observations
are aligned by `sim/step_info`: observation k of an episode is the image (and pose, depth, camera
info) with the step info's stamp; the transition k -> k+1 takes the actions *as applied* and the
reward, terminated and truncated flags from step info k+1. Commands (`motor/command`,
`camera/cmd_vel`) are what was asked, not what was done, and are not needed.

`read_episodes` validates while it reads and raises `BagError` naming the bag and the reason for a
bag that must not be used: unreadable, a stream of the wrong type, two groups in one bag, an
observation without its step info (or the other way round), a repeated stamp, a gap in an episode's
steps, an episode going on after its end, non-finite rewards, actions or poses. Only an incomplete
*last* observation set (a salvaged bag cut mid-write) is dropped, and said so in `Episodes.notes`.
`trainable` adds the trainer's own checks (what `TrainerCore.scan` and `sugarl-bag check` both call);
`fill_replay` refuses (before adding anything) images or actions of another size than the replay's,
and, for the reproject PVM, observations without depth, pose or camera info (`check_fit`).
"""
from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sugarl_ros.core.bags import DESCRIPTION, TOPICS, BagError, typestore
from sugarl_ros.core.camera import quat_wxyz_to_matrix
from sugarl_ros.core.checks import STACKED, frame_encoding, stamp_ns
from sugarl_ros.core.fovea import FoveaGrid
from sugarl_ros.core.spaces import Spaces

REQUIRED = ("camera/image_raw", "sim/step_info")


@dataclass
class Observation:
    stamp: int
    episode: int
    step: int
    rgb: np.ndarray                       # HxWx3 uint8 (HxWx1 for mono8)
    depth: np.ndarray | None              # HxW float32 (metres), when recorded
    pose: np.ndarray | None               # 4x4 world_from_optical, when recorded
    reward: float                         # env reward of the step that led here (0 at an episode start)
    terminated: bool
    truncated: bool
    success: bool
    motor: np.ndarray                     # motor action applied in that step (empty at an episode start)
    sensory: np.ndarray                   # sensory action applied in that step


@dataclass
class Episodes:
    """The episodes (or episode fragments) of one bag, each a list of consecutive observations."""

    bag: Path
    episodes: list[list[Observation]] = field(default_factory=list)
    intrinsics: np.ndarray | None = None
    notes: list[str] = field(default_factory=list)   # what was trimmed or is worth knowing
    description: dict | None = None                  # what made it (sim/description): {"backend", "parameters", ...}

    @property
    def transitions(self) -> int:
        return sum(len(e) - 1 for e in self.episodes)


def _suffix(topic: str) -> str | None:
    for name in TOPICS:
        if topic == name or topic.endswith("/" + name):
            return name
    return None


_UINT8_CHANNELS = {"mono8": 1, **STACKED}   # a grey frame (the Atari canvas), a crop's frame history


def _image(msg, path: Path, stamp: int) -> np.ndarray:
    data = np.asarray(msg.data, np.uint8)
    if msg.encoding in ("rgb8", "bgr8") and len(data) == msg.height * msg.width * 3:
        rgb = data.reshape(msg.height, msg.width, 3)
        return rgb[..., ::-1].copy() if msg.encoding == "bgr8" else rgb
    channels = _UINT8_CHANNELS.get(msg.encoding)
    if channels and len(data) == msg.height * msg.width * channels:
        return data.reshape(msg.height, msg.width, channels)
    if msg.encoding == "32FC1" and len(data) == msg.height * msg.width * 4:
        return data.view(">f4" if msg.is_bigendian else "<f4").astype(np.float32).reshape(msg.height, msg.width)
    raise BagError(f"bag {path}: image at stamp {stamp} ns is {msg.encoding} {msg.width}x{msg.height} with {len(data)} bytes")


def _pose(msg) -> np.ndarray:
    p, o = msg.pose.position, msg.pose.orientation
    t = np.eye(4)
    t[:3, :3] = quat_wxyz_to_matrix(np.array([o.w, o.x, o.y, o.z]))
    t[:3, 3] = [p.x, p.y, p.z]
    return t


def read_episodes(path: str | os.PathLike, geometry: bool = True) -> Episodes:
    """The validated episodes of a finished bag; BagError names the bag and what is wrong with it.
    geometry=False leaves camera/depth unread (only the reproject PVM modes need it)."""
    from rosbags.highlevel import AnyReader

    path = Path(path)
    out = Episodes(path)
    by_stamp: dict[int, dict[str, object]] = {}
    try:
        with AnyReader([path], default_typestore=typestore()) as reader:
            streams, namespaces = {}, set()   # connection id -> its DESIGN.md stream name, found once
            for c in reader.connections:
                name = _suffix(c.topic)
                if name is None:
                    continue
                if c.msgtype != TOPICS[name]:
                    raise BagError(f"bag {path}: topic {c.topic} has type {c.msgtype}, expected {TOPICS[name]}")
                namespaces.add(c.topic[: len(c.topic) - len(name)])
                streams[c.id] = name
            if len(namespaces) > 1:
                raise BagError(f"bag {path}: streams of several groups {sorted(namespaces)}; one bag per group")
            missing = [t for t in REQUIRED if t not in streams.values()]
            if missing:
                raise BagError(f"bag {path}: no {', '.join(missing)} stream")
            skipped = ("camera/cmd_vel", "motor/command") + (() if geometry else ("camera/depth",))
            wanted = [c for c in reader.connections if c.id in streams and streams[c.id] not in skipped]
            for c, timestamp, raw in reader.messages(connections=wanted):
                name = streams[c.id]
                msg = reader.deserialize(raw, c.msgtype)
                if name == DESCRIPTION:   # unstamped: the backend and its settings
                    out.description = parse_description(msg.data, path)
                    continue
                stamp = stamp_ns(msg.header.stamp)
                pieces = by_stamp.setdefault(stamp, {})
                if name in pieces:
                    raise BagError(f"bag {path}: two {name} messages at stamp {stamp} ns")
                pieces[name] = msg
    except BagError:
        raise
    except Exception as exc:   # rosbags' reader and deserialiser errors: a damaged or truncated bag
        raise BagError(f"bag {path}: unreadable ({type(exc).__name__}: {exc})") from exc
    _assemble(out, by_stamp)
    return out


def read_description(path: str | os.PathLike) -> dict | None:
    """A finished bag's sim/description alone (no other stream is read); None when it has none. BagError
    for a bag that cannot be read or a description that is not one."""
    from rosbags.highlevel import AnyReader

    path = Path(path)
    try:
        with AnyReader([path], default_typestore=typestore()) as reader:
            wanted = [c for c in reader.connections if _suffix(c.topic) == DESCRIPTION and c.msgtype == TOPICS[DESCRIPTION]]
            for c, _, raw in reader.messages(connections=wanted):
                return parse_description(reader.deserialize(raw, c.msgtype).data, path)
    except BagError:
        raise
    except Exception as exc:   # rosbags' reader and deserialiser errors: a damaged or truncated bag
        raise BagError(f"bag {path}: unreadable ({type(exc).__name__}: {exc})") from exc
    return None


def parse_description(text: str, path: Path) -> dict:
    """A bag's sim/description (JSON: "backend", "parameters" of its settings, "image_encoding"); BagError
    names the bag when it is not one."""
    import json

    try:
        found = json.loads(text)
    except ValueError as exc:
        raise BagError(f"bag {path}: its {DESCRIPTION} is not JSON ({exc})") from None
    if not isinstance(found, dict) or not isinstance(found.get("backend"), str) or not isinstance(found.get("parameters"), dict):
        raise BagError(f"bag {path}: its {DESCRIPTION} names no backend and parameters: {text[:200]!r}")
    return found


def _assemble(out: Episodes, by_stamp: dict[int, dict[str, object]]) -> None:
    path, stamps = out.bag, sorted(by_stamp)
    if stamps and set(REQUIRED) - set(by_stamp[stamps[-1]]):
        have = sorted(by_stamp[stamps[-1]])
        out.notes.append(f"dropped the incomplete last observation at stamp {stamps[-1]} ns (has only {have})")
        stamps = stamps[:-1]
    current: list[Observation] = []
    for stamp in stamps:
        pieces = by_stamp[stamp]
        absent = [t for t in REQUIRED if t not in pieces]
        if absent:
            raise BagError(f"bag {path}: the observation at stamp {stamp} ns has no {', '.join(absent)}")
        info = pieces["sim/step_info"]
        if "camera/camera_info" in pieces and out.intrinsics is None:
            out.intrinsics = np.array(pieces["camera/camera_info"].k, np.float64).reshape(3, 3)
        obs = Observation(
            stamp=stamp, episode=int(info.episode_id), step=int(info.step),
            rgb=_image(pieces["camera/image_raw"], path, stamp),
            depth=_image(pieces["camera/depth"], path, stamp) if "camera/depth" in pieces else None,
            pose=_pose(pieces["camera/pose"]) if "camera/pose" in pieces else None,
            reward=float(info.reward), terminated=bool(info.terminated), truncated=bool(info.truncated),
            success=bool(info.success), motor=np.asarray(info.motor_action, np.float32),
            sensory=np.asarray(info.sensory_action, np.float32))
        finite = [np.isfinite(obs.reward), np.all(np.isfinite(obs.motor)), np.all(np.isfinite(obs.sensory)),
                  obs.pose is None or np.all(np.isfinite(obs.pose))]
        if not all(finite):
            raise BagError(f"bag {path}: the observation at stamp {stamp} ns has a non-finite "
                           f"{['reward', 'motor action', 'sensory action', 'camera pose'][finite.index(False)]}")
        if current and obs.episode == current[-1].episode:
            if obs.step != current[-1].step + 1:
                raise BagError(f"bag {path}: episode {obs.episode} jumps from step {current[-1].step} to {obs.step} "
                               f"at stamp {stamp} ns (a gap)")
            if current[-1].terminated or current[-1].truncated:
                raise BagError(f"bag {path}: episode {obs.episode} goes on after its end at step {current[-1].step}")
        else:
            if current:
                out.episodes.append(current)
            if obs.step != 0:
                out.notes.append(f"episode {obs.episode} starts at step {obs.step} (recording began mid-episode)")
            current = []
        current.append(obs)
    if current:
        out.episodes.append(current)


@dataclass(frozen=True)
class Fit:
    """What a bag must fit to train an agent: the sizes (set by the agent, or by the first bag of a new
    one) and the streams its config needs (`AgentFamily.fit` makes one of an agent config and its spaces)."""

    frame_shape: tuple[int, int] | None = None   # (height, width) of the images
    motor_dim: int | None = None
    geometry: bool = False     # the reproject PVM: depth (of the image's size), pose and camera_info
    poses: bool = False        # inverse_stabilise: a pose at every observation
    channels: int | None = None          # image channels (3 rgb8, 1 mono8); None: any
    motor_actions: int | None = None     # a discrete motor action: [index] in 0..motor_actions-1
    view: FoveaGrid | None = None        # a foveal view: each step's [option, row, col] is one of its moves
    spaces: Spaces | None = None         # the agent's: a bag that says what made it (sim/description) must match

    @classmethod
    def of_replay(cls, replay) -> "Fit":
        return cls(tuple(replay.frames.shape[2:]), replay.motor.shape[1], replay.depth is not None, replay.pose is not None,
                   replay.frames.shape[1])


def trainable(path: str | os.PathLike, fit: Fit) -> tuple[Episodes, Fit]:
    """The episodes the trainer takes from a finished bag, and the fit with the sizes it sets; BagError
    (naming the bag and the reason) when the trainer would skip it: every check of `read_episodes`, a
    bag without an observation, and, for the first bag of a new agent, images that are not square (the
    encoder's) or no transition to learn the motor action size from; then `check_fit`. The trainer
    (`TrainerCore.scan`) and `sugarl-bag check` both call this. A bag made by another backend, task,
    game or view says so first, whatever else it lacks."""
    episodes = read_episodes(path, geometry=fit.geometry)
    if episodes.description is not None and fit.spaces is not None:
        check_description(episodes, fit.spaces)
    if not episodes.episodes:
        raise BagError(f"bag {episodes.bag}: no observation")
    if fit.frame_shape is None or fit.motor_dim is None:
        h, w = episodes.episodes[0][0].rgb.shape[:2]
        if h != w:
            raise BagError(f"bag {episodes.bag}: the agent's encoder needs square images, got {w}x{h}")
        motor_dim = next((len(o.motor) for e in episodes.episodes for o in e[1:]), None)
        if motor_dim is None:
            raise BagError(f"bag {episodes.bag}: no transition to learn the motor action size from")
        fit = dataclasses.replace(fit, frame_shape=(h, w), motor_dim=motor_dim)
    check_fit(episodes, fit)
    return episodes, fit


def check_fit(episodes: Episodes, fit: Fit) -> None:
    """BagError when a bag's actions, images or streams do not fit (sizes of `fit`, streams its config needs).
    What made the bag (its description) is `trainable`'s first check, not repeated here."""
    motor_dim, frame_shape, geometry, poses = fit.motor_dim, tuple(fit.frame_shape), fit.geometry, fit.poses
    for episode in episodes.episodes:
        for obs in episode:
            if obs.step > episode[0].step:
                if obs.motor.shape != (motor_dim,):
                    raise BagError(f"bag {episodes.bag}: motor actions of size {obs.motor.size}, the agent's is {motor_dim}")
                _check_motor_index(episodes.bag, obs, fit)
            if fit.channels is not None and obs.rgb.shape[2] != fit.channels:
                raise BagError(f"bag {episodes.bag}: an image of {obs.rgb.shape[2]} channels at stamp {obs.stamp} ns, the "
                               f"agent's have {fit.channels} ({frame_encoding(fit.channels)})")
            if obs.rgb.shape[:2] != frame_shape:
                raise BagError(f"bag {episodes.bag}: an image of {obs.rgb.shape[1]}x{obs.rgb.shape[0]} at stamp {obs.stamp} ns, "
                               f"the replay's are {frame_shape[1]}x{frame_shape[0]}")
            if geometry and (obs.depth is None or obs.pose is None or obs.depth.shape != frame_shape):
                raise BagError(f"bag {episodes.bag}: the reproject PVM needs camera/depth (of the image's size) and "
                               f"camera/pose at every observation; stamp {obs.stamp} ns has not")
            if poses and obs.pose is None:
                raise BagError(f"bag {episodes.bag}: inverse_stabilise needs camera/pose at every observation; "
                               f"stamp {obs.stamp} ns has none")
    if fit.view is not None:
        _check_view(episodes, fit.view)
    if (geometry or poses) and episodes.intrinsics is None:
        raise BagError(f"bag {episodes.bag}: the reproject PVM and inverse_stabilise need camera/camera_info")


def description_spaces(description: dict) -> Spaces:
    """The spaces of the backend and settings a bag's description names (ValueError: unknown ones)."""
    from sugarl_ros.core import backends
    from sugarl_ros.core.params import from_parameters

    spec = backends.backend(description["backend"])
    return spec.spaces(spec.settings(from_parameters(backends.BackendSettings, description["parameters"])))


def check_description(episodes: Episodes, spaces: Spaces) -> None:
    """BagError naming what a bag was made by, where that is not the agent's backend, task, game or view."""
    described = episodes.description
    try:
        theirs = description_spaces(described)
    except ValueError as exc:
        raise BagError(f"bag {episodes.bag}: made by backend {described['backend']} with settings this stack cannot "
                       f"read: {exc}") from None
    if theirs.backend != spaces.backend:
        raise BagError(f"bag {episodes.bag}: made by backend {theirs.backend} ({theirs.task}); the agent learns on "
                       f"{spaces.backend} (an agent for it: backend={theirs.backend}{_settings_hint(described)})")
    conflicts = spaces.conflicts(theirs)
    if conflicts:
        raise BagError(f"bag {episodes.bag}: made by backend {theirs.backend} with {'; '.join(conflicts)} "
                       f"(a bag of another task, game or view; an agent for it: {_settings_hint(described)[2:] or 'the defaults'})")


def _settings_hint(described: dict) -> str:
    """', key=value' for each of a description's parameters that is not its backend's default."""
    from sugarl_ros.core import backends
    from sugarl_ros.core.backends import BackendSettings

    defaults = backends.description(described["backend"], BackendSettings())["parameters"]
    return "".join(f", {k}={v}" for k, v in described["parameters"].items() if defaults.get(k) != v)


def _check_motor_index(bag: Path, obs: Observation, fit: Fit) -> None:
    """BagError for a discrete motor action (SUGARL-DQN's) that is not one of the game's (another game's bag)."""
    if fit.motor_actions is not None:
        index = float(obs.motor[0])
        if index != int(index) or not 0 <= index < fit.motor_actions:
            raise BagError(f"bag {bag}: motor action {index:g} at stamp {obs.stamp} ns is not one of the game's "
                           f"{fit.motor_actions} actions (a bag of another game?)")


def _check_view(episodes: Episodes, view: FoveaGrid) -> None:
    """BagError unless every step's recorded crop (step info [option, row, col]) is where the view's option
    puts it from the previous crop: a bag of another fovea, grid, move size or sensory mode does not fit."""
    for episode in episodes.episodes:
        for before, obs in zip(episode, episode[1:]):
            short = next((o for o in (before, obs) if o.sensory.size < 3), None)
            if short is not None:   # named by its own stamp: the previous step's crop may be the short one
                raise BagError(f"bag {episodes.bag}: the sensory action at stamp {short.stamp} ns has {short.sensory.size} "
                               "values; a foveal view's step info holds [option, row, col, ...]")
            option, here = obs.sensory[0], obs.sensory[1:3].astype(np.int64)
            try:
                if option != int(option):
                    raise ValueError(f"option {option:g} is not an integer")
                expected = view.apply(before.sensory[1:3].astype(np.int64), int(option))
            except ValueError as exc:
                raise BagError(f"bag {episodes.bag}: the sensory option at stamp {obs.stamp} ns does not fit the agent's "
                               f"view ({view.mode}, {view.options} options): {exc}") from None
            if not np.array_equal(expected, here):
                raise BagError(f"bag {episodes.bag}: at stamp {obs.stamp} ns option {int(option)} took the crop to "
                               f"{here.tolist()}, where the agent's view ({view.describe()}) puts it at "
                               f"{expected.tolist()} (a bag of another view?)")


def fill_replay(replay, episodes: Episodes) -> int:
    """Add a bag's episodes to the replay; returns the transitions added. BagError (nothing added) when
    the bag's actions or images do not fit the replay (`check_fit`)."""
    check_fit(episodes, Fit.of_replay(replay))
    added = 0
    for episode in episodes.episodes:
        first = episode[0]
        # the fold key: the recording group's folder and the bridge's episode id (stable across rebuilds)
        replay.add_first(first.rgb, first.depth, first.pose, episode_step=first.step,
                         key=f"{episodes.bag.parent.name}/{first.episode}")
        for obs in episode[1:]:   # the replay keeps the sensory values it has room for (SUGARL-DQN: the option)
            replay.add_step(obs.motor, obs.sensory[: replay.sensory.shape[1]], obs.reward, obs.rgb, obs.terminated,
                            obs.truncated, obs.depth, obs.pose)
            added += 1
    return added
