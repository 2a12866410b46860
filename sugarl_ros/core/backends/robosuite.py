"""The Robosuite backend's spec (pure, light: no robosuite or MuJoCo import): its settings, the spaces
it declares and how a policy sends it a camera motion. Its runtime is `sim_bridge.backends.robosuite`.

A robot arm in a Robosuite task seen only through a 5-DoF camera: continuous motor actions (the arm
controller's, their size set by the robot and controller: taken from the data) and a continuous 5-D
sensory action (x, y, z, yaw, pitch, each in [-1, 1] of the per-step limits), sent as a camera Twist.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sugarl_ros.core.backends.spec import BackendSpec
from sugarl_ros.core.camera import SENSORY_DIM, CameraLimits, sensory_action_to_twist
from sugarl_ros.core.spaces import Box, Spaces


@dataclass(frozen=True)
class RenderSettings:
    """Visual effects of the learning camera; all off is cheapest and is the default."""

    shadows: bool = False       # render shadows
    reflections: bool = False   # render reflections
    skybox: bool = False        # render the skybox
    msaa: bool = False          # 4x multisample anti-aliasing


@dataclass(frozen=True)
class EnvConfig:
    """Everything that defines an active-camera episode; defaults are the paper's Robosuite setting."""

    task: str = "Lift"                  # any single-arm robosuite task
    robot: str = "Panda"                # robosuite robot
    controller: str = "OSC_POSE"        # robosuite part controller of the arm
    image_width: int = 84               # camera image width, pixels
    image_height: int = 84              # camera image height, pixels
    action_repeat: int = 2              # simulator control steps per agent step
    control_freq: float = 20.0          # Hz of the simulator controller
    horizon: int = 500                  # simulator control steps per episode (robosuite's convention); 0: no time limit (free_run by hand)
    reward_shaping: bool = True         # robosuite's dense (shaped) reward
    camera: CameraLimits = field(default_factory=CameraLimits)        # per-step limits, workspace, pitch range
    render: RenderSettings = field(default_factory=RenderSettings)    # visual effects of the camera
    depth: bool = field(default=True, metadata={"param": "publish_depth"})  # render and publish camera/depth
    model_seed: int = 0                 # seeds what robosuite randomises once at construction (e.g. Lift's cube size)
    start_yaw_deg: float = 0.0          # the start view's yaw from sideview (deg, positive turns left): e.g. a look-away view
    start_yaw_range_deg: float = 0.0    # each episode starts at a yaw drawn uniformly within +-this of start_yaw_deg

    def __post_init__(self) -> None:
        for name in ("image_width", "image_height", "action_repeat", "horizon"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < (0 if name == "horizon" else 1):
                raise ValueError(f"{name} must be a {'non-negative' if name == 'horizon' else 'positive'} integer, got {value!r}")
        if not (8 <= self.image_width <= 4096 and 8 <= self.image_height <= 4096):
            raise ValueError(f"image size must be within 8..4096 pixels, got {self.image_width}x{self.image_height}")
        if not (math.isfinite(self.control_freq) and self.control_freq > 0):
            raise ValueError(f"control_freq must be a positive number of Hz, got {self.control_freq!r}")
        if not (math.isfinite(self.start_yaw_range_deg) and 0 <= self.start_yaw_range_deg <= 180):
            raise ValueError(f"start_yaw_range_deg must be within [0, 180], got {self.start_yaw_range_deg!r}")

    @property
    def step_duration(self) -> float:
        """Sim seconds per agent step."""
        return self.action_repeat / self.control_freq


class RobosuiteSpec(BackendSpec):
    """robosuite: a Robosuite task, a 5-DoF camera (DESIGN.md's main setting)."""

    name, settings_type, runtime = "robosuite", EnvConfig, "sim_bridge.backends.robosuite:RobosuiteBackend"
    eval_views = ("learned", "random", "fixed", "raster")
    suite = "sim_bridge.backends.robosuite_runs"   # its grids: launch configs x seeds through sugarl-experiment
    description = "a Robosuite task seen through a movable 5-DoF camera (continuous actions)"

    def spaces(self, settings: EnvConfig) -> Spaces:
        # the motor size is the controller's and the image the bridge's: the policy and the trainer take them
        # from the data (an observation, a bag), so one config serves any image size
        return Spaces(self.name, Box(None), Box(SENSORY_DIM), 3, None, settings.task, settings.action_repeat)

    def step_duration(self, settings: EnvConfig) -> float:
        return settings.step_duration

    def sensory_command(self, sensory: np.ndarray, settings: EnvConfig, step_s: float | None = None) -> tuple[str, object]:
        dt = settings.step_duration if step_s is None else step_s
        linear, yaw_rate, pitch_rate = sensory_action_to_twist(sensory, dt, settings.camera)
        return "camera/cmd_vel", (tuple(float(v) for v in linear), (0.0, pitch_rate, yaw_rate))

    def image_size(self, settings: EnvConfig) -> tuple[int, int]:
        return settings.image_width, settings.image_height

    def describe(self, settings: EnvConfig) -> str:
        return f"{settings.task} with {settings.robot} ({settings.image_width}x{settings.image_height})"
