"""What the command output makes of the policy's camera Twist for a real pan-tilt head (pure: numpy).

The policy's sensory action arrives as a Twist scaled for one step of 1/rate_hz (`camera/cmd_vel`): a
pan-tilt unit takes pan from angular.z and tilt from angular.y (REP-103: positive tilt looks down); the
linear components are dropped and counted. `PanTilt` turns each into a joint command:

1. each joint's velocity is clamped to `max_velocity`;
2. smoothed exponentially, v = alpha v_new + (1 - alpha) v_prev (`smoothing` alpha; 1: none);
3. its change limited to `max_acceleration` x dt;
4. no faster toward a soft limit [`position_min`, `position_max`] than lets it stop there at
   `max_acceleration`, then integrated from the current position (the newest JointState where one comes,
   else the last command) and held inside the limits; a head found outside them is brought back within
   `max_velocity` and `max_acceleration`, never in one jump.

The safe command (disarmed, stale images, a silent policy): velocity outputs command 0; position outputs
hold the last commanded position (or, before any, the measured one, even outside the soft limits: a safe
command never moves the head) and never command 0 rad on their own.
`Watchdog` says when it applies, whenever any of these holds: it is disarmed; a position output does not know
where the head is (no JointState yet and no `initial_position`: it would integrate from a guess); the
newest image is older than `stale_after_s` (by the arrival of the camera adapter's images, `frames_topic`:
it makes one from each fresh camera image, and none from stale ones; a camera's own clock may be anything);
or the policy has not answered for 2 periods. A velocity output without either integrates its soft limits'
position estimate from 0.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sugarl_ros.core import params

JOINTS = 2   # pan, tilt


@dataclass(frozen=True)
class OutputConfig:
    """The command output's parameters (config/command_output.yaml)."""

    output: str = "float64_array"        # twist | float64_array | joint_trajectory (sugarl_ros.ros.outputs)
    command_topic: str = ""              # where the commands go ('' : the output's usual topic, see README)
    command_mode: str = "position"       # float64_array: position (integrated) | velocity
    twist_topic: str = "camera/cmd_vel"  # the policy's camera Twist
    frames_topic: str = "camera/image_raw"  # the camera adapter's images: each one a fresh camera image (they keep commands live)
    joint_state_topic: str = ""          # the unit's sensor_msgs/JointState ('' : positions are the commands' own)
    joint_names: list[str] = field(default_factory=lambda: ["pan", "tilt"])             # pan joint, tilt joint
    position_min: list[float] = field(default_factory=lambda: [-1.57, -0.5])           # soft limits (rad)
    position_max: list[float] = field(default_factory=lambda: [1.57, 0.8])             # soft limits' upper ends (rad)
    max_velocity: list[float] = field(default_factory=lambda: [1.0, 1.0])              # rad/s
    max_acceleration: list[float] = field(default_factory=lambda: [4.0, 4.0])          # rad/s^2
    initial_position: list[float] = field(default_factory=list)   # where integration starts without a JointState ([]: unknown)
    smoothing: float = 0.5               # alpha of the exponential smoothing of velocities (1: none)
    rate_hz: float = 10.0                # the adapter's rate: a trajectory point is 1/rate_hz ahead; the watchdog's period
    stale_after_s: float = 0.5           # images older than this (s since arrival) make the command safe
    armed_at_start: bool = False         # start armed (else: std_srvs/SetBool on `enable` arms it)

    def __post_init__(self) -> None:
        for name in ("joint_names", "position_min", "position_max", "max_velocity", "max_acceleration", "initial_position"):
            if len(getattr(self, name)) != JOINTS and not (name == "initial_position" and not self.initial_position):
                raise ValueError(f"parameter {name} must have {JOINTS} values (pan, tilt), got {list(getattr(self, name))}")
        lo, hi = np.asarray(self.position_min, float), np.asarray(self.position_max, float)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo < hi)):
            raise ValueError(f"parameters position_min {list(lo)} must be finite and below position_max {list(hi)}")
        for name in ("max_velocity", "max_acceleration"):
            if not all(math.isfinite(v) and v > 0 for v in getattr(self, name)):
                raise ValueError(f"parameter {name} must be positive numbers, got {list(getattr(self, name))}")
        if self.initial_position and not np.all((lo <= np.asarray(self.initial_position)) & (np.asarray(self.initial_position) <= hi)):
            raise ValueError(f"parameter initial_position {list(self.initial_position)} is outside the soft limits")
        if not 0 < self.smoothing <= 1:
            raise ValueError(f"parameter smoothing (alpha) must be in (0, 1], got {self.smoothing}")
        if not (self.rate_hz > 0 and self.stale_after_s > 0):
            raise ValueError(f"parameters rate_hz and stale_after_s must be > 0, got {self.rate_hz}, {self.stale_after_s}")
        if self.command_mode not in ("position", "velocity"):
            raise ValueError(f"parameter command_mode must be position or velocity, got {self.command_mode!r}")

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class JointCommand:
    """One command for the unit: positions and velocities (rad, rad/s) of (pan, tilt); `safe`: the safe command
    (velocities 0; positions held)."""

    positions: np.ndarray
    velocities: np.ndarray
    safe: bool = False


def twist_rates(linear, angular) -> tuple[np.ndarray, bool]:
    """(pan, tilt) rates from a Twist's components, and whether it asked for any linear motion (dropped)."""
    rates = np.array([float(angular[2]), float(angular[1])])
    return rates, any(abs(float(v)) > 1e-12 for v in linear) or abs(float(angular[0])) > 1e-12


def stoppable(room: np.ndarray, step: np.ndarray, dt: float) -> np.ndarray:
    """The fastest speed (per joint) from which steps of dt, each `step` slower than the last, stop within `room`:
    the v whose braking distance dt (v + (v - step) + (v - 2 step) + ...) is `room` (piecewise linear in v)."""
    out = np.zeros_like(room, dtype=float)
    for j, (r, u) in enumerate(zip(room / dt, step)):
        n = 0
        while True:   # on [n u, (n + 1) u) the distance is dt ((n + 1) v - u n (n + 1) / 2)
            v = (r + u * n * (n + 1) / 2) / (n + 1)
            if v < (n + 1) * u:
                out[j] = v
                break
            n += 1
    return out


class PanTilt:
    """The commanded state of the unit and the steps above (module docstring)."""

    def __init__(self, cfg: OutputConfig) -> None:
        self.cfg = cfg
        self.lo, self.hi = np.asarray(cfg.position_min, float), np.asarray(cfg.position_max, float)
        self.position = np.asarray(cfg.initial_position or [0.0] * JOINTS, float)   # the last command's (or measured) position
        self.velocity = np.zeros(JOINTS)
        self.measured: np.ndarray | None = None
        self.commanded = False   # a position was commanded (so the safe command holds it)
        self.linear_dropped = 0

    def measure(self, positions) -> None:
        """The unit's measured (pan, tilt), where a JointState comes: integration goes on from it."""
        self.measured = np.asarray(positions, float)

    def command(self, rates: np.ndarray, dt: float) -> JointCommand:
        """The command for the policy's (pan, tilt) rates over the next dt s."""
        cfg = self.cfg
        dt = max(float(dt), 1e-6)
        wanted = np.clip(np.nan_to_num(np.asarray(rates, float)), -np.asarray(cfg.max_velocity), cfg.max_velocity)
        smooth = cfg.smoothing * wanted + (1.0 - cfg.smoothing) * self.velocity
        step = np.asarray(cfg.max_acceleration) * dt
        velocity = self.velocity + np.clip(smooth - self.velocity, -step, step)
        start = self.measured if self.measured is not None else self.position
        room = np.where(velocity > 0, self.hi - start, start - self.lo).clip(min=0.0)
        limit = stoppable(room, np.asarray(cfg.max_acceleration) * dt, dt)
        velocity = np.clip(velocity, -limit, limit)
        target = np.clip(start + velocity * dt, self.lo, self.hi)   # never a position outside the soft limits ...
        # ... but a head found outside them comes back within the velocity and acceleration limits, not in a jump
        reach = np.minimum(np.abs(self.velocity) + step, cfg.max_velocity) * dt
        target = start + np.clip(target - start, -reach, reach)
        velocity = np.clip((target - start) / dt, -np.asarray(cfg.max_velocity), cfg.max_velocity)   # cut at a limit
        self.position, self.velocity, self.commanded = target, velocity, True
        return JointCommand(target.copy(), velocity.copy())

    def safe(self) -> JointCommand | None:
        """The safe command: velocity 0 and the held position (None for a position output before any position
        is known: nothing to hold)."""
        self.velocity = np.zeros(JOINTS)
        if self.commanded:
            held = self.position
        elif self.measured is not None:   # where the head is, even outside the soft limits: a safe command never moves it
            held = self.measured
        else:
            held = None
        return JointCommand(held.copy() if held is not None else None, np.zeros(JOINTS), safe=True)


@dataclass
class Watchdog:
    """Whether commands may go out: armed, images fresh, the policy answering (module docstring)."""

    period: float
    stale_after: float
    armed: bool = False
    position_known: bool = True        # a position output knows where the head is (a JointState or initial_position)
    last_image: float = -math.inf      # arrival (monotonic s) of the newest image
    last_command: float = -math.inf    # arrival of the policy's newest Twist
    reason: str = "no image yet"       # why commands are safe now ('' : they are live)
    cause: str = "start"               # its kind: disarmed | unknown | stale | silent | '' (what a change of is said once)

    def check(self, now: float) -> tuple[str, str]:
        """(the kind, the words) of why the command must be the safe one now (('', '') : it need not)."""
        if not self.armed:
            return "disarmed", "disarmed (call the enable service with true to arm)"
        if not self.position_known:
            return "unknown", ("the head's position is unknown: no JointState on joint_state_topic yet and no "
                               "initial_position (a position output would integrate from a guess)")
        if now - self.last_image > self.stale_after:
            return "stale", ("no image yet" if self.last_image == -math.inf
                             else f"the newest image is {now - self.last_image:.2f} s old (stale_after_s {self.stale_after})")
        if now - self.last_command > 2 * self.period:
            return "silent", ("no policy command yet" if self.last_command == -math.inf else
                              f"the policy has not answered for {now - self.last_command:.2f} s (2 periods: {2 * self.period:.2f} s)")
        return "", ""

    def update(self, now: float) -> tuple[str, bool]:
        """(the reason now, whether its kind changed since the last call: the moment to say so once)."""
        cause, self.reason = self.check(now)
        changed, self.cause = cause != self.cause, cause
        return self.reason, changed


def params_yaml() -> str:
    return params.ros_params_yaml(OutputConfig, "command_output", "python -m sugarl_ros.core.pan_tilt > config/command_output.yaml")


if __name__ == "__main__":
    from sugarl_ros.core import pan_tilt   # the importable module (not __main__), so the header names it

    print(pan_tilt.params_yaml(), end="")
