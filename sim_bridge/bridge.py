"""ROS-free core of the sim_bridge node: lockstep and free-run stepping, input validation, sim time,
episodes, counters, for any backend (`sim_bridge.backends`).

The node only converts messages to the plain values these methods take and publishes the
observations they return, so every rule of DESIGN.md's step semantics is tested without ROS
(test/test_bridge_core.py):

- lockstep: a motor command must answer the pending observation (its stamp), else it is rejected;
  the step applies the latest valid Twist received since that observation (none: the camera holds
  still); Twists from before an observation never answer it;
- free-run: each tick applies the latest commands, a command older than `cmd_timeout` counting as zero;
- after a terminal or truncated observation the next episode starts at once (`auto_reset`);
- sim time advances one step per step and per reset, so stamps never repeat or go back;
- bad input (wrong length, NaN/inf, stale stamps, and what the backend refuses: roll, a non-action) is
  rejected and counted; what the backend clips (out-of-range motor values) is counted; the applied
  (clamped) motion is reported in each observation.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from sim_bridge import backends
from sim_bridge.backends.base import Backend
from sugarl_ros.core import params
from sugarl_ros.core.backends import BACKENDS, BackendSettings
from sugarl_ros.core.checks import InputRejected, Rejections
from sugarl_ros.core.durable import CounterFile

NS_PER_S = 1_000_000_000


@dataclass
class Observation:
    """One observation set: everything the bridge publishes with one stamp."""

    stamp_ns: int
    rgb: np.ndarray
    depth: np.ndarray
    world_from_optical: np.ndarray
    episode_id: int
    step: int
    reward: float
    terminated: bool
    truncated: bool
    success: bool
    motor_action: np.ndarray
    sensory_action: np.ndarray
    camera_delta: np.ndarray
    extras: dict[str, np.ndarray] = field(default_factory=dict)   # the backend's extra image topics (camera/periphery)

    @property
    def episode_over(self) -> bool:
        return self.terminated or self.truncated


@dataclass
class RejectionCounters(Rejections):
    """Cumulative counts of input the bridge refused or altered (by kind in `reasons`)."""

    rejected_motor_commands: int = 0
    clipped_motor_commands: int = 0
    rejected_cmd_vel: int = 0


MODES = ("lockstep", "free_run")
RUNTIME_PARAMETERS = ("cmd_timeout", "republish_period")   # the parameters that may change while running
DEPRECATED_PARAMETERS = {"workspace_min": "camera_workspace_min", "workspace_max": "camera_workspace_max",
                         "pitch_min_deg": "camera_pitch_min_deg", "pitch_max_deg": "camera_pitch_max_deg"}


def check_mode(mode: str) -> None:
    if mode not in MODES:
        raise ValueError(f"parameter mode must be one of {MODES}, got {mode!r}")


@dataclass(frozen=True)
class BridgeConfig:
    """Everything the sim_bridge node is configured with; its ROS parameters are these fields, flattened
    (`params.parameters(BridgeConfig)`: the env's own names, camera_*, render_*, then the node's)."""

    backend: str = "robosuite"         # the simulator (sugarl_ros.core.backends): robosuite (5-DoF camera) | atari (foveal crop)
    backends: BackendSettings = field(default_factory=BackendSettings, metadata={"prefix": ""})  # every backend's settings
    seed: int = 0                      # seed of the first episode (-1: unseeded)
    mode: str = "lockstep"             # lockstep | free_run
    auto_reset: bool = True            # start the next episode right after a terminal or truncated observation
    cmd_timeout: float = 0.5           # free_run: commands older than this many seconds count as zero (runtime)
    republish_period: float = 1.0      # lockstep: seconds between repeats of a pending observation set (runtime)
    state_file: str = ""               # where the sim clock and episode count survive a restart ('' : not kept)

    def __post_init__(self) -> None:
        check_mode(self.mode)
        if self.backend not in BACKENDS:
            raise ValueError(f"parameter backend must be one of {sorted(BACKENDS)}, got {self.backend!r}")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < -1:
            raise ValueError(f"parameter seed must be an integer >= -1, got {self.seed!r}")
        if not isinstance(self.auto_reset, bool):
            raise ValueError(f"parameter auto_reset must be true or false, got {self.auto_reset!r}")
        for name in RUNTIME_PARAMETERS:
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not (0 < value < 3600):
                raise ValueError(f"parameter {name} must be a number of seconds in (0, 3600), got {value!r}")

    def with_value(self, name: str, value) -> "BridgeConfig":
        """This config with one runtime parameter changed (ValueError names a bad value)."""
        if name not in RUNTIME_PARAMETERS:
            raise ValueError(f"parameter {name} is read-only")
        return replace(self, **{name: float(value) if isinstance(value, int) and not isinstance(value, bool) else value})


def make_backend(config: BridgeConfig) -> Backend:
    """The simulator a bridge with this config steps (its backend's, from its settings)."""
    return backends.make(config.backend, config.backends, max(config.seed, 0))


def params_yaml() -> str:
    """config/sim_bridge.yaml: every parameter of the node with its default and description."""
    return params.ros_params_yaml(BridgeConfig, "sim_bridge", "python -m sim_bridge.bridge > config/sim_bridge.yaml")


def episode_events(observations: list[Observation], step_duration: float, cause: str,
                   cut: Observation | None = None) -> list[str]:
    """What a person driving the camera should hear of these observations: each episode end (with how
    long it ran) and each start (with what started it: `cause`, e.g. auto_reset or sim/reset). `cut`:
    the last observation of an episode a reset ends before its own end."""
    events = []
    if cut is not None and not cut.episode_over:
        events.append(f"episode {cut.episode_id} ended: cut by {cause} after {cut.step} steps "
                      f"({cut.step * step_duration:.1f} s of sim time)")
    for obs in observations:
        if obs.episode_over:
            events.append(f"episode {obs.episode_id} ended: {'terminated' if obs.terminated else 'truncated'} after "
                          f"{obs.step} steps ({obs.step * step_duration:.1f} s of sim time)")
        elif obs.step == 0:
            events.append(f"episode {obs.episode_id} started ({cause}): the camera is back at its start view")
    return events


def waiting_note(waited_s: float, pending: Observation, policy_status: str) -> tuple[bool, str]:
    """What a lockstep bridge says after waiting `waited_s` for the command answering `pending`: (deliberate,
    line). A policy that holds the step back on purpose says why on policy/status (`policy_status`: the
    trainer owes updates, the recorder has not joined): a note, not a warning; otherwise the policy may be gone."""
    where = f"the motor/command answering stamp {pending.stamp_ns} ns (episode {pending.episode_id}, step {pending.step})"
    if policy_status:
        return True, f"waiting {waited_s:.0f} s for {where}: the policy holds it back ({policy_status})"
    return False, f"waiting {waited_s:.0f} s for {where}: is the policy running?"


class BridgeCore:
    """Steps a backend's simulator (`sim_bridge.backends.base.Backend`) on validated commands and keeps a
    monotonic sim clock. What a motor or sensory command means is the backend's (`motor_command`,
    `sensory_command`); the rules of DESIGN.md's step semantics are the same for every backend.
    """

    def __init__(self, env: Backend, mode: str = "lockstep", auto_reset: bool = True, state_file: str = "") -> None:
        check_mode(mode)
        self.env, self.mode, self.auto_reset = env, mode, auto_reset
        self.counters = RejectionCounters()
        self.sim_time_ns = 0
        self.episode_id = -1
        # a restarted bridge goes on from the sim time and episode count it had: stamps never repeat or go
        # back across a respawn (saved before each observation is published, so the next one is later)
        self._counter = CounterFile(state_file, ("sim_time_ns", "episode_id"), "delete it to start the sim clock at 0") \
            if state_file else None
        saved = self._counter.load() if self._counter else None
        if saved:
            self.sim_time_ns, self.episode_id = saved["sim_time_ns"], saved["episode_id"]
        self.step_index = 0
        self.steps_taken = 0        # agent steps since the bridge started (for rates)
        self.last: Observation | None = None
        self._step_ns = int(round(env.step_duration * NS_PER_S))
        self._twist: np.ndarray | None = None   # sensory action of the latest valid sensory command
        self._twist_time = -math.inf
        self._motor: np.ndarray | None = None   # free-run: the latest valid motor command
        self._motor_time = -math.inf

    @property
    def motor_dim(self) -> int:
        return self.env.motor_dim

    @property
    def step_duration(self) -> float:
        return self.env.step_duration

    def reset(self, seed: int | None = None, keep_commands: bool = False) -> Observation:
        """New episode; sim time advances by one step so stamps never repeat or go back. The commands
        are forgotten (a free-run auto-reset keeps them: a person's joystick stays where it is)."""
        obs, info = self.env.reset(seed=seed)
        self.episode_id += 1
        self.step_index = 0
        self.sim_time_ns += self._step_ns
        self.last = self._observation(obs, 0.0, False, False, info)
        if self.mode == "lockstep" or not keep_commands:
            self._twist = None      # sensory commands sent before this observation do not answer it
        if not keep_commands:
            self._motor = None
        return self.last

    # --- commands ---------------------------------------------------------------------------------
    def on_sensory(self, topic: str, payload, now: float) -> np.ndarray:
        """A sensory command on `topic` (at wall time `now`; its payload as the backend's spec defines it):
        validated, it becomes the camera command (the latest one answers the step); raises InputRejected."""
        try:
            sensory = self.env.sensory_command(topic, payload)
        except InputRejected as exc:
            raise self._count("rejected_cmd_vel", exc) from None
        self._twist, self._twist_time = sensory, now
        return sensory

    def on_twist(self, linear: tuple[float, float, float], angular: tuple[float, float, float], now: float) -> np.ndarray:
        """A Twist on camera/cmd_vel (`on_sensory`)."""
        return self.on_sensory("camera/cmd_vel", (linear, angular), now)

    def on_motor(self, action: np.ndarray, stamp_ns: int, now: float) -> list[Observation]:
        """A motor command stamped `stamp_ns` (at wall time `now`); returns the observations to publish.

        lockstep: it must answer the pending observation; the step applies it with the latest valid
        sensory command since that observation (none: the camera holds still). free_run: it is kept for
        the next tick and nothing is published. Raises InputRejected for a bad or stale command.
        """
        action = self.validate_motor(action)
        if self.mode == "free_run":
            self._motor, self._motor_time = action, now
            return []
        if self.last is None or stamp_ns != self.last.stamp_ns:
            raise self.reject_stale_motor(stamp_ns)
        if self.last.episode_over:
            raise self._reject("rejected_motor_commands", "motor_episode_over",
                               "motor/command answers the last observation of an episode: call sim/reset (auto_reset is off)")
        return self.advance(action, self._twist if self._twist is not None else self.env.zero_sensory())

    def free_run_tick(self, now: float, timeout: float) -> list[Observation]:
        """free_run: one step with the latest commands; a command older than `timeout` s counts as zero.
        Nothing happens after an episode's end until sim/reset (auto_reset off)."""
        if self.last is None or self.last.episode_over:
            return []
        motor = self._motor if now - self._motor_time <= timeout else None
        twist = self._twist if now - self._twist_time <= timeout else None
        return self.advance(self.env.zero_motor() if motor is None else motor,
                            self.env.zero_sensory() if twist is None else twist)

    def advance(self, motor: np.ndarray, sensory: np.ndarray) -> list[Observation]:
        """One step; returns its observation, and the next episode's first after an episode end (auto_reset)."""
        out = [self.step(motor, sensory)]
        if self.mode == "lockstep":
            self._twist = None      # the next observation needs a sensory command of its own
        if out[0].episode_over and self.auto_reset:
            out.append(self.reset(keep_commands=self.mode == "free_run"))
        return out

    def step(self, motor_action: np.ndarray, sensory_action: np.ndarray) -> Observation:
        """Apply one validated motor action and sensory action."""
        if self.last is None or self.last.episode_over:
            raise RuntimeError("step() needs a running episode: reset first")
        obs, reward, terminated, truncated, info = self.env.step(motor_action, sensory_action)
        self.step_index += 1
        self.steps_taken += 1
        self.sim_time_ns += self._step_ns
        self.last = self._observation(obs, reward, terminated, truncated, info)
        return self.last

    def validate_motor(self, action: np.ndarray) -> np.ndarray:
        """The motor action to apply (the backend's rule: clipped into range, or refused); raise
        InputRejected for a wrong length, NaN/inf, or a command the backend refuses."""
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (self.motor_dim,):
            raise self._reject("rejected_motor_commands", "motor_wrong_length",
                               f"motor/command has {action.size} values, the env needs {self.motor_dim}")
        if not np.all(np.isfinite(action)):
            raise self._reject("rejected_motor_commands", "motor_not_finite", "motor/command contains NaN or inf")
        try:
            applied, clipped = self.env.motor_command(action)
        except InputRejected as exc:
            raise self._count("rejected_motor_commands", exc) from None
        if clipped:
            self.counters.clipped_motor_commands += 1
            self.counters.count("motor_out_of_range")
        return applied

    def reject_stale_motor(self, stamp_ns: int) -> InputRejected:
        """Count a lockstep motor command that answers an observation other than the latest one."""
        pending = self.last.stamp_ns if self.last is not None else None
        return self._reject("rejected_motor_commands", "motor_stale_stamp",
                            f"motor/command stamp {stamp_ns} ns does not match the pending observation {pending} ns")

    def _count(self, counter: str, exc: InputRejected) -> InputRejected:
        setattr(self.counters, counter, getattr(self.counters, counter) + 1)
        self.counters.count(exc.kind)
        return exc

    def _reject(self, counter: str, kind: str, message: str) -> InputRejected:
        return self._count(counter, InputRejected(kind, message))

    def _observation(self, obs: dict, reward: float, terminated: bool, truncated: bool, info: dict) -> Observation:
        if self._counter:
            self._counter.save(sim_time_ns=self.sim_time_ns, episode_id=max(self.episode_id, 0))
        return Observation(
            stamp_ns=self.sim_time_ns, rgb=obs["rgb"], depth=obs["depth"], world_from_optical=obs["pose"],
            episode_id=self.episode_id, step=self.step_index, reward=float(reward), terminated=terminated,
            truncated=truncated, success=info["success"], motor_action=info["motor_action"],
            sensory_action=info["sensory_action"], camera_delta=info["camera_delta"],
            extras={topic: obs[topic] for topic in self.env.extra_images if topic in obs},
        )


if __name__ == "__main__":
    from sim_bridge import bridge   # the importable module (not __main__), so the header names it

    print(bridge.params_yaml(), end="")
