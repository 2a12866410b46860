"""DeepMind Control with a foveal crop (the paper's third benchmark): what defines an episode (pure, light:
no dm_control or MuJoCo import). Its env is `sim_bridge.dmc_env`.

The paper's setting and its reference code (elicassion/sugarl `drqv2_dmc_sugarl.py` with active-gym's DMC
wrapper), which the defaults follow:
- six tasks (TASKS), the full frame 84x84 rendered from camera 0 (DrQ-v2's; cartpole's camera 0 is fixed,
  not tracking), the motor action held for `action_repeat` 2 control steps (DrQ-v2's DMC setting, every task
  here), 1,000 control steps an episode, so 500 agent steps: budgets (the paper's 0.1M transitions) count
  agent steps;
- the observation the last 3 frames (the reference's frame stack) cut at the crop's newest position, on a
  frame-sized canvas of zeros (its `mask_out`), no periphery;
- relative control: the actor's sensory output is 2 continuous values in [-1, 1], the crop's velocity as a
  Twist carries it (linear.y left, linear.z up, in moves per step); each is thresholded at +-0.5 (the
  reference's `get_discretized_sensory_action`: within +-0.5 no move, beyond it one move that way), so the
  crop stays or makes one of the 8 compass moves of (84 - fovea) // 4 pixels per axis (the reference's
  `sensory_action_step`; `fovea.twist_to_option` rounds at the same +-0.5). The replay keeps the continuous
  output (the critic reads it, as the reference's does); step_info reports the move applied.
- beta (BETA): the reference's `get_sugarl_reward_scale_dmc`, an agent step's share of a reference agent's
  episode return (its value / 500 agent steps).
"""
from __future__ import annotations

from dataclasses import dataclass

from sugarl_ros.core.fovea import FoveaGrid, FrameChannels

# the paper's six tasks, "domain-task" as DrQ-v2 names them
TASKS = ("ball_in_cup-catch", "cartpole-swingup", "cheetah-run", "dog-fetch", "fish-swim", "walker-walk")
# r_sugarl's weight per task: the reference code's (an episode return of a reference agent / 500 agent steps)
BETA = {"ball_in_cup-catch": 320 / 500, "cartpole-swingup": 380 / 500, "cheetah-run": 245 / 500, "dog-fetch": 4.5 / 500,
        "fish-swim": 64 / 500, "walker-walk": 290 / 500}
THRESHOLD = 0.5   # |sensory output| above this moves the crop along that axis (the reference's thresh)


def split_task(task: str) -> tuple[str, str]:
    """("cartpole", "swingup") of "cartpole-swingup"; ValueError for a name without a domain and a task."""
    domain, sep, name = task.partition("-")
    if not (sep and domain and name):
        raise ValueError(f"a DMC task is 'domain-task' (one of {', '.join(TASKS)}), got {task!r}")
    return domain, name


@dataclass(frozen=True)
class DmcConfig(FrameChannels):
    """Everything that defines an active-vision DMC episode; defaults are the paper's (its reference code's)."""

    task: str = "cartpole-swingup"      # "domain-task" of the dm_control suite (the paper's: TASKS)
    frame_size: int = 84                # side of the rendered full frame, pixels
    camera_id: int = 0                  # the MuJoCo camera rendered (DrQ-v2's 0)
    grayscale: bool = False             # luminance (1 channel) or RGB (3; DrQ-v2's)
    action_repeat: int = 2              # control steps per agent step, the motor action held (DrQ-v2's DMC setting)
    fovea: int = 50                     # side of the foveal crop (the paper: 20, 30, 50; = frame_size: the full view)
    frame_history: int = 3              # frames one observation shows, all cut at the newest crop position (reference: 3)
    start_view: str = "upper_left"      # crop position at each reset: upper_left (the reference's (0, 0)) | center | bottom_right
    move_pixels: int = 0                # pixels per crop move along each axis; 0: (frame_size - fovea) // 4 (the reference's)
    episode_control_steps: int = 1000   # control steps an episode, at most the task's own limit (the paper's: 1,000)

    def __post_init__(self) -> None:
        split_task(self.task)
        for name in ("frame_size", "action_repeat", "frame_history", "fovea", "episode_control_steps"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if self.camera_id < 0 or self.move_pixels < 0:
            raise ValueError(f"camera_id and move_pixels must be >= 0, got {self.camera_id} and {self.move_pixels}")
        self.grid   # raises on a fovea larger than the frame or an unknown start view

    @property
    def grid(self) -> FoveaGrid:
        """The crop's positions and moves: relative, stay or 8 compass moves of `move_pixels` (a full view: none)."""
        step = self.move_pixels or max(1, (self.frame_size - self.fovea) // 4)
        return FoveaGrid(self.frame_size, self.fovea, "relative", move_pixels=step, moves="compass",
                         history=self.frame_history, start_view=self.start_view)

    @property
    def beta(self) -> float:
        """r_sugarl's weight for this task (BETA; 1.0, the reference's default, for another task)."""
        return BETA.get(self.task, 1.0)
