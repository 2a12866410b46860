"""Active-camera Robosuite env: a gymnasium.Env whose only observation is a movable camera.

The agent acts on the arm (motor action, the robosuite controller's action) and
on a 5-DoF camera `active_view` (sensory action), both normalised to [-1, 1].
The camera starts at Robosuite's `sideview` pose. One agent step applies the
camera motion, then repeats the motor action `action_repeat` times.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import replace
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from sugarl_ros.core.backends.robosuite import EnvConfig, RenderSettings
from sugarl_ros.core.camera import SENSORY_DIM, CameraLimits, CameraPose, apply_sensory_action, intrinsics
from sim_bridge.render import CameraRenderer

ACTIVE_CAMERA = "active_view"
INITIAL_CAMERA = "sideview"


def single_arm_tasks() -> list[str]:
    """Names of the registered robosuite tasks with one robot arm."""
    from robosuite.environments.base import REGISTERED_ENVS
    from robosuite.environments.manipulation.manipulation_env import ManipulationEnv

    names = []
    for name, cls in REGISTERED_ENVS.items():
        if name.startswith("_") or not issubclass(cls, ManipulationEnv) or name.startswith("TwoArm"):
            continue
        names.append(name)
    return sorted(names)


def _robosuite_env_class(task: str) -> type:
    """A subclass of the robosuite task that adds the active camera to the model before it compiles."""
    from robosuite.environments.base import REGISTERED_ENVS

    tasks = single_arm_tasks()
    if task not in tasks:
        raise ValueError(f"unknown task {task!r}: choose one of the single-arm robosuite tasks {', '.join(tasks)}")
    base = REGISTERED_ENVS[task]

    def _load_model(self: Any) -> None:
        base._load_model(self)
        source = self.model.worldbody.find(f"./camera[@name='{INITIAL_CAMERA}']")
        attrib = dict(source.attrib) if source is not None else {"pos": "0 1.3 1.5", "quat": "0 0 0.6 0.8"}
        attrib.update(name=ACTIVE_CAMERA, mode="fixed")
        self.model.worldbody.append(ET.Element("camera", attrib=attrib))

    name = f"_ActiveCamera{task}"
    cls = type(name, (base,), {"_load_model": _load_model})
    REGISTERED_ENVS.pop(name, None)  # robosuite's metaclass registers every subclass
    return cls


def _arm_controller_config(robot: str, controller: str) -> dict:
    """Robosuite composite config driving only the single arm ("right") with the named part controller."""
    from robosuite.controllers import ALL_PART_CONTROLLERS, load_composite_controller_config, load_part_controller_config

    if controller not in ALL_PART_CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}: choose one of {', '.join(ALL_PART_CONTROLLERS)}")
    try:
        composite = load_composite_controller_config(controller="BASIC", robot=robot)
    except Exception as exc:  # robosuite raises bare Exceptions for unknown names
        raise ValueError(f"unknown robot {robot!r}: {exc}") from exc
    arm = composite["body_parts"]["right"]
    if controller != arm["type"]:
        arm = dict(load_part_controller_config(default_controller=controller), gripper=arm.get("gripper", {"type": "GRIP"}))
    # Only the arm: the other parts of the BASIC config (left, torso, head, base, legs) do not exist on
    # a single-arm robot, and robosuite warns about each of them at every construction.
    composite["body_parts"] = {"right": arm}
    return composite


class ActiveCameraEnv(gym.Env):
    """Robosuite task seen only through a movable camera (gymnasium API).

    Action: concat(motor action (robosuite's, e.g. 7 for Panda OSC_POSE), sensory
    action (5: x, y, z, yaw, pitch in the camera body frame)), all in [-1, 1].
    Observation: {"rgb": HxWx3 uint8 top row first, "depth": HxW float32 metres,
    "pose": 4x4 world_from_optical}. `intrinsics` holds K.
    Episode end: never terminated (Lift's success does not end it); truncated after `horizon`
    simulator control steps (`horizon` 0: never, for a camera driven by hand).
    """

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, config: EnvConfig = EnvConfig()) -> None:
        self.config = config
        controller = _arm_controller_config(config.robot, config.controller)
        cls = _robosuite_env_class(config.task)
        try:
            self._env = cls(
                robots=config.robot,
                controller_configs=controller,
                has_renderer=False,
                has_offscreen_renderer=False,
                use_camera_obs=False,
                reward_shaping=config.reward_shaping,
                control_freq=config.control_freq,
                horizon=config.horizon or 2**31 - 1,   # never reached with ignore_done; 0 is this env's "no limit"
                ignore_done=True,
                hard_reset=False,
                seed=config.model_seed,
            )
        except Exception as exc:
            if "robot" in str(exc).lower() or isinstance(exc, (KeyError, AssertionError)):
                raise ValueError(f"cannot build task {config.task!r} with robot {config.robot!r}: {exc}") from exc
            raise
        self._sim = self._env.sim
        self._model = self._sim.model._model
        self._data = self._sim.data._data
        self._camera_id = self._sim.model.camera_name2id(ACTIVE_CAMERA)
        self._initial_pose = CameraPose.from_mujoco(self._model.cam_pos[self._camera_id].copy(),
                                                    self._model.cam_quat[self._camera_id].copy())
        self._initial_pose.yaw += math.radians(config.start_yaw_deg)
        self.camera_pose = self._initial_pose.copy()
        self._renderer = CameraRenderer(self._model, self._camera_id, config.image_width, config.image_height, config.render)
        fovy = float(self._model.cam_fovy[self._camera_id])
        self.intrinsics = intrinsics(fovy, config.image_width, config.image_height)
        low, high = self._env.action_spec
        self.motor_dim = int(len(low))
        self.action_space = gym.spaces.Box(-1.0, 1.0, (self.motor_dim + SENSORY_DIM,), np.float32)
        h, w = config.image_height, config.image_width
        self.observation_space = gym.spaces.Dict({
            "rgb": gym.spaces.Box(0, 255, (h, w, 3), np.uint8),
            "depth": gym.spaces.Box(0.0, np.inf, (h, w), np.float32),
            "pose": gym.spaces.Box(-np.inf, np.inf, (4, 4), np.float64),
        })
        self._control_steps = 0
        self._needs_reset = True

    @property
    def control_steps(self) -> int:
        """Simulator control steps taken in the current episode."""
        return self._control_steps

    @property
    def robosuite_env(self):
        """The wrapped robosuite task env (its objects, success check, sim), for tools and tests."""
        return self._env

    @property
    def model(self):
        """The mujoco.MjModel the simulation runs now (the same object for the env's whole life: resets never
        recompile it)."""
        return self._env.sim.model._model

    def body_position(self, name: str) -> np.ndarray:
        """World position (m) of a MuJoCo body by name, e.g. robosuite_env.cube.root_body in Lift."""
        body = self._sim.model.body_name2id(name)
        return self._data.xpos[body].copy()

    @property
    def sim_time(self) -> float:
        """Physics time of the MuJoCo simulation in seconds (advances by step_duration per agent step)."""
        return float(self._data.time)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Start an episode; a seed makes object placement, robot noise and the start yaw reproducible."""
        super().reset(seed=seed)
        if seed is not None:
            self._env.rng.bit_generator.state = np.random.default_rng(seed).bit_generator.state
        self._env.reset()
        self._control_steps = 0
        self._needs_reset = False
        self.camera_pose = self._initial_pose.copy()
        if self.config.start_yaw_range_deg:   # from gymnasium's np_random (seeded by reset), not robosuite's RNG
            self.camera_pose.yaw += math.radians(self.np_random.uniform(-1, 1) * self.config.start_yaw_range_deg)
        self._place_camera()
        zeros = np.zeros(SENSORY_DIM)
        return self._observe(), self._info(zeros, zeros, np.zeros(self.motor_dim))

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        """One agent step: move the camera, then apply the motor action action_repeat times."""
        if self._needs_reset:
            raise RuntimeError("step() called before reset() or after the episode ended")
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {action.shape}")
        if not np.all(np.isfinite(action)):
            raise ValueError("action contains NaN or inf")
        motor = np.clip(action[: self.motor_dim], -1.0, 1.0)
        self.camera_pose, applied = apply_sensory_action(self.camera_pose, action[self.motor_dim:], self.config.camera)
        self._place_camera()
        reward = 0.0
        for _ in range(self.config.action_repeat):
            _, r, _, _ = self._env.step(motor)
            reward += float(r)
            self._control_steps += 1
        terminated = False
        truncated = 0 < self.config.horizon <= self._control_steps
        self._needs_reset = terminated or truncated
        normalised = applied / self.config.camera.step_limits
        return self._observe(), reward, terminated, truncated, self._info(applied, normalised, motor)

    def segmentation(self) -> np.ndarray:
        """The model geom id seen at each pixel of the current camera view (HxW int32, -1 for none)."""
        return self._renderer.segment(self._data)

    def part_geoms(self) -> dict[str, np.ndarray]:
        """Model geom ids of the robot's gripper, of its arm (the robot's links, gripper excluded) and of
        the task's objects, by the naming prefixes robosuite gives their bodies."""
        env, m = self._env, self.model
        bodies = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(b)) or "" for b in m.geom_bodyid]
        grippers = tuple(g.naming_prefix for r in env.robots for g in r.gripper.values())
        arms = tuple(r.robot_model.naming_prefix for r in env.robots)
        objects = tuple(o.naming_prefix for o in env.model.mujoco_objects)
        pick = lambda prefixes: np.array([i for i, b in enumerate(bodies) if b.startswith(prefixes)], np.int32)  # noqa: E731
        return {"gripper": pick(grippers), "arm": pick(arms), "object": pick(objects)}

    def render_camera(self, pose: CameraPose) -> dict:
        """Render the current scene from another camera pose without changing the env (for tests and tools)."""
        current = self.camera_pose
        self.camera_pose = pose
        self._place_camera()
        try:
            return self._observe()
        finally:
            self.camera_pose = current
            self._place_camera()

    def close(self) -> None:
        self._renderer.close()
        self._env.close()

    def _place_camera(self) -> None:
        """Write the camera pose into the model, and into the data so it renders without a forward pass."""
        cid = self._camera_id
        quat = self.camera_pose.mujoco_quat
        self._model.cam_pos[cid] = self.camera_pose.position
        self._model.cam_quat[cid] = quat
        self._data.cam_xpos[cid] = self.camera_pose.position
        self._data.cam_xmat[cid] = (self.camera_pose.world_from_body @ np.array(
            [[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])).reshape(-1)

    def _observe(self) -> dict:
        rgb, depth = self._renderer.render(self._data, depth=self.config.depth)
        if depth is None:
            depth = np.zeros(rgb.shape[:2], np.float32)
        return {"rgb": rgb, "depth": depth, "pose": self.camera_pose.world_from_optical}

    def _info(self, applied: np.ndarray, normalised: np.ndarray, motor: np.ndarray) -> dict:
        return {
            "success": bool(self._env._check_success()),
            "camera_delta": applied,
            "sensory_action": normalised,
            "motor_action": motor,
            "control_steps": self._control_steps,
        }


def make_env(**overrides: Any) -> ActiveCameraEnv:
    """Build the env from EnvConfig field overrides (camera/render accept dicts)."""
    if isinstance(overrides.get("camera"), dict):
        overrides["camera"] = CameraLimits(**overrides["camera"])
    if isinstance(overrides.get("render"), dict):
        overrides["render"] = RenderSettings(**overrides["render"])
    return ActiveCameraEnv(replace(EnvConfig(), **overrides))
