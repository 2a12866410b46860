"""Two tiny image tasks (plain numpy, a few dozen pixels a side) on which the real SugarlAgent must learn.

They are test and bench fixtures, not product envs. Both follow the active-camera contract in
miniature: a motor action (2-D) and a 5-D sensory action in [-1, 1] per step, an RGB uint8 frame
(H, W, 3) as the only observation, episodes cut by a time limit (truncated, never terminated).

- `Reach`: a red dot moved by the motor action must reach a green target; reward -distance. The
  camera sees the whole scene (the sensory action is ignored).
- `Track`: a white square moves by the motor action inside a 40x40 world that the agent sees only
  through a 20x20 camera window moved by sensory[0:2] (right, down). Env reward 0: only the
  sensorimotor reward can teach the camera where to look.
- `Corridor`: a dot on a line, moved by motor[0], starts near the left end. The left end pays 0.1,
  the right end 1.0, and reaching either *terminates* the episode (a true terminal, not a time limit).
  The right end lies more steps away than an n-step return spans, so only the bootstrap term
  gamma^n' Q(o_{t+n'}) can carry its value back to the start: without it the agent settles for 0.1.

`run_episodes` is the actor loop of the stack (PVM -> act -> env -> replay -> updates when due),
written against the public API the nodes use.
"""
from __future__ import annotations

import numpy as np

from sugarl_ros.core.agents.drq import SugarlAgent
from sugarl_ros.core.pvm import PVMBuffer
from sugarl_ros.core.replay import ReplayBuffer


# Small networks, a short schedule and a higher learning rate than the paper's (which is sized for 100k
# steps): the point is that the real act/update loop learns, not the paper's budget.
TOY = dict(hidden_dim=128, feature_dim=32, batch_size=128, lr=1e-3, inverse_lr=1e-3, update_every=1, replay_size=20_000, tau=0.02,
           shift_pad=1)   # 1 px of a 20-24 px image: about what 4 px is of 84
REACH = dict(TOY, gamma=0.9, learning_starts=400, std_steps=3000, frame_stack=1, sensory_policy="fixed")
# Corridor: random motor actions see the far end in ~7% of the episodes. Trained on its own actions, the actor
# of 3 seeds in 8 learned only the near end (0.1) and pushed left at -1 from then on (Q ~0.09): its data no
# longer showed the far end. It trains on random motor actions (off-policy), the corridor behind the block lit.
CORRIDOR = dict(TOY, gamma=0.9, learning_starts=1000, std_steps=1500, frame_stack=1, sensory_policy="fixed")
# Track scores r_sugarl in-sample (the paper's code): in 2,100 steps its held-out inverse models do not beat
# the blind guess (held-out error 0.27-0.33 against 0.316, flatten or pool readout, negative or information
# reward; learned camera 0.24-0.31 in view against 0.38 random): the object moves 3 px a step in a 20 px
# window and the 4-px grid that shows the camera's own motion aliases at its top speed. The held-out
# reward is tested on its own (test_held_out_r_sugarl_...); this test guards the sensory critic and actor.
TRACK = dict(TOY, gamma=0.8, learning_starts=600, std_steps=2000, frame_stack=2, beta=1.0, sugarl_heldout=False)


class Reach:
    size, horizon, speed = 24, 20, 0.12

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)

    def reset(self) -> np.ndarray:
        self.pos, self.goal = self.rng.uniform(0.1, 0.9, 2), self.rng.uniform(0.1, 0.9, 2)
        self.t = 0
        return self.render()

    def render(self) -> np.ndarray:
        img = np.zeros((self.size, self.size, 3), np.uint8)
        for channel, p in ((1, self.goal), (0, self.pos)):
            y, x = np.clip((p * (self.size - 3)).round().astype(int), 0, self.size - 3)
            img[y:y + 3, x:x + 3, channel] = 255
        return img

    def step(self, motor: np.ndarray, sensory: np.ndarray) -> tuple[np.ndarray, float, bool, dict]:
        self.pos = np.clip(self.pos + self.speed * np.clip(motor[:2], -1, 1), 0.0, 1.0)
        self.t += 1
        reward = -float(np.linalg.norm(self.pos - self.goal))
        return self.render(), reward, self.t >= self.horizon, {}


class Corridor:
    """A red block on a line between two true terminals: the left end (0.1) one step from the start, the
    right end (1.0) five steps away. The corridor behind the block is lit, so that where the block is
    reads from the image at a glance (with the block alone, a policy that pushes left near the start
    pushed left everywhere)."""

    size, horizon, speed = 24, 20, 0.15
    start, left_end, right_end = 0.2, 0.05, 0.95
    left_reward, right_reward = 0.1, 1.0

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)

    def reset(self) -> np.ndarray:
        self.pos, self.t = self.start + self.rng.uniform(-0.03, 0.03), 0
        return self.render()

    def render(self) -> np.ndarray:
        img = np.zeros((self.size, self.size, 3), np.uint8)
        img[:, :2, 2] = img[:, -2:, 1] = 255                       # blue left end, green right end
        x = int(round(self.pos * (self.size - 4))) + 1
        img[10:14, 2:x, 0] = 120                                   # the corridor behind the block
        img[10:14, x:x + 3, 0] = 255
        return img

    def step(self, motor: np.ndarray, sensory: np.ndarray) -> tuple[np.ndarray, float, bool, dict]:
        self.pos = float(np.clip(self.pos + self.speed * np.clip(motor[0], -1, 1), 0.0, 1.0))
        self.t += 1
        at_left, at_right = self.pos <= self.left_end, self.pos >= self.right_end
        reward = self.left_reward if at_left else self.right_reward if at_right else 0.0
        terminated = at_left or at_right
        return self.render(), reward, terminated or self.t >= self.horizon, {"terminated": terminated, "success": at_right}


class Track:
    world, window, square, horizon = 40, 20, 5, 30
    object_speed, camera_speed = 3.0, 4.0

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)

    def reset(self) -> np.ndarray:
        self.obj = self.rng.uniform(0, self.world - self.square, 2)
        self.cam = self.rng.uniform(0, self.world - self.window, 2)
        self.t = 0
        return self.render()

    def visible(self) -> bool:
        """At least a quarter of the square lies inside the camera window."""
        lo, hi = np.maximum(self.obj, self.cam), np.minimum(self.obj + self.square, self.cam + self.window)
        return bool(np.prod(np.clip(hi - lo, 0, None)) >= self.square ** 2 / 4)

    def render(self) -> np.ndarray:
        world = np.zeros((self.world, self.world, 3), np.uint8)
        world[::4, :, 2] = 60                       # faint grid lines: the camera's own motion is visible
        world[:, ::4, 2] = 60
        y, x = self.obj.round().astype(int)
        world[y:y + self.square, x:x + self.square] = 255
        cy, cx = self.cam.round().astype(int)
        return world[cy:cy + self.window, cx:cx + self.window].copy()

    def step(self, motor: np.ndarray, sensory: np.ndarray) -> tuple[np.ndarray, float, bool, dict]:
        self.obj = np.clip(self.obj + self.object_speed * np.clip(motor[:2], -1, 1), 0, self.world - self.square)
        self.cam = np.clip(self.cam + self.camera_speed * np.clip(sensory[:2], -1, 1), 0, self.world - self.window)
        self.t += 1
        return self.render(), 0.0, self.t >= self.horizon, {"visible": self.visible()}


class FovealMotion:
    """The 2D active view in miniature, with ActiveAtariEnv's API (reset, step, canvas; dict actions).

    A 36x36 grey frame seen through an 18x18 crop at one of 2x2 cells. Only the bottom-right cell (3)
    shows what the motor action did: a bright 4x4 square there stands at the left, middle or right
    according to the last motor action (3 of them). The other cells hold a texture fixed for the episode.
    Env reward 0: only r_sugarl can teach the sensory head where to look (the sensory option at t picks
    the cell that o_t+1 shows, and only cell 3 tells the inverse model a^o_t). With `quit_action`, motor
    action 2 also ends the episode (terminated, as a lost life in Atari): staying in the game is worth
    only what r_sugarl pays for it.
    """

    frame, fovea, square, horizon = 36, 18, 4, 25
    informative = 3

    def __init__(self, seed: int = 0, quit_action: bool = False) -> None:
        from sugarl_ros.core.fovea import FoveaGrid

        self.quit_action = quit_action
        self.grid = FoveaGrid(self.frame, self.fovea, "absolute", cells=2)
        self.rng = np.random.default_rng(seed)
        self.motor_actions = 3

    def _observation(self) -> dict:
        image = self.texture.copy()
        c = 19 + 6 * self.last
        image[self.row:self.row + self.square, c:c + self.square] = 255
        self.image = image[:, :, None]
        return {"fovea": self.grid.crop(self.image, self.position), "position": self.position.copy()}

    def reset(self):
        self.texture = self.rng.integers(0, 120, (self.frame, self.frame), dtype=np.uint8)
        self.row = int(self.rng.integers(18, 36 - self.square + 1))
        self.last = int(self.rng.integers(3))
        self.position = self.grid.positions[int(self.rng.integers(4))].copy()
        self.t = 0
        return self._observation(), {}

    def step(self, action: dict):
        self.last = int(action["motor"])
        self.position = self.grid.apply(self.position, int(action["sensory"]))
        self.t += 1
        quit_now = self.quit_action and self.last == 2
        return self._observation(), 0.0, quit_now, self.t >= self.horizon and not quit_now, {"raw_reward": 0.0}

    def canvas(self, obs: dict) -> np.ndarray:
        return self.grid.canvas(obs["fovea"], obs["position"])


class SpriteInCell:
    """Motion inside the crop, in miniature: what the paper's PVM shows and a PVM of canvases does not.

    A 36x36 grey frame seen through an 18x18 crop that a raster scan moves to the next of 2x2 cells every
    step (`scripted.scripted_options`), so the crop holds cell 3 (bottom right) every 4th observation. A
    3x3 sprite in cell 3 moves 4 px left, not at all, or 4 px right with the motor action (3 actions; round
    the cell from one side to the other), and jumps to a random place in the cell every 4 steps, in step
    with the raster, one step after the crop left the cell: the action shows only in the sprite's motion
    between two frames in a row. With the
    crop's `history` of frames (the paper profile: 4) the observation that holds cell 3 shows the sprite
    before and after the action; with one frame a step, the sprite was last seen before it jumped.
    """

    frame, fovea, sprite, step_px, period = 36, 18, 3, 4, 4

    def __init__(self, seed: int = 0, history: int = 1) -> None:
        from sugarl_ros.core.fovea import FoveaGrid

        self.grid = FoveaGrid(self.frame, self.fovea, "absolute", cells=2, history=history)
        self.rng = np.random.default_rng(seed)
        self.motor_actions = 3

    def _spawn(self) -> None:   # the sprite's top-left anywhere in cell 3
        self.sprite_at = 18 + self.rng.integers(0, 18 - self.sprite + 1, 2)

    def _observation(self) -> dict:
        image = np.full((self.frame, self.frame, 1), 40, np.uint8)
        r, c = self.sprite_at
        image[r:r + self.sprite, c:c + self.sprite] = 255
        self.frames = np.concatenate([self.frames[..., 1:], image], axis=2)
        return {"fovea": self.grid.crop(self.frames, self.position), "position": self.position.copy()}

    def reset(self):
        from sugarl_ros.core.scripted import scripted_options

        self.t, self.frames = 0, np.zeros((self.frame, self.frame, self.grid.history), np.uint8)
        self._raster = lambda t: int(scripted_options("raster", self.grid, t))
        self.position = self.grid.positions[self.grid.options - 1].copy()
        self._spawn()
        return self._observation(), {}

    def step(self, motor: int):
        """The sensory option is the raster's (the step's own): returns (obs, the cell o_t+1 shows)."""
        # across the cell and round again: where the sprite is tells nothing of the actions that moved it there
        self.sprite_at[1] = 18 + (self.sprite_at[1] - 18 + self.step_px * (int(motor) - 1)) % (18 - self.sprite + 1)
        self.position = self.grid.apply(self.position, self._raster(self.t))
        self.t += 1
        if self.t % self.period == 1:
            self._spawn()
        return self._observation(), self._raster(self.t - 1)

    def canvas(self, obs: dict) -> np.ndarray:
        return self.grid.canvas(obs["fovea"], obs["position"])


def run_episodes(agent: SugarlAgent, env, episodes: int, replay: ReplayBuffer | None = None, explore: bool = True,
                 motor_policy=None, sensory_policy=None, rng: np.random.Generator | None = None) -> dict:
    """Run episodes; with a replay, record every step and train whenever updates are due.

    motor_policy / sensory_policy: 'random' replaces that action with a uniform one (e.g. the random
    motor actions of the sensory test, or the random-camera baseline). Returns the mean return, the
    fraction of steps with the object in view (Track) and the last update's metrics.
    """
    rng = rng or np.random.default_rng(0)
    pvm = PVMBuffer(agent.cfg.frame_stack, agent.cfg.pvm_mode)
    returns, visible, successes, metrics = [], [], [], {}
    for _ in range(episodes):
        frame, done, total, success = env.reset(), False, 0.0, False
        pvm.reset()
        pvm.push(frame, None, np.eye(4))
        if replay is not None:
            replay.add_first(frame)
        while not done:
            motor, sensory = agent.act(pvm.observation(np.eye(3)), explore=explore, episode_step=env.t)
            if motor_policy == "random":
                motor = rng.uniform(-1, 1, motor.shape).astype(np.float32)
            if sensory_policy == "random":
                sensory = rng.uniform(-1, 1, sensory.shape).astype(np.float32)
            frame, reward, done, info = env.step(motor, sensory)
            total += reward
            visible.append(info.get("visible", False))
            success = success or info.get("success", False)
            pvm.push(frame, None, np.eye(4))
            if replay is not None:
                terminated = info.get("terminated", False)
                replay.add_step(motor, sensory, reward, frame, terminated=terminated, truncated=done and not terminated)
                for _ in range(agent.updates_due()):
                    metrics = agent.update(replay.sample())
        returns.append(total)
        successes.append(success)
    return {"return": float(np.mean(returns)), "in_view": float(np.mean(visible)), "success": float(np.mean(successes)),
            "metrics": metrics}


def train(cfg, env, size: int, steps: int, seed: int = 0, **loop) -> tuple[SugarlAgent, dict]:
    """A fresh agent (motor dim 2) trained on `env` for `steps` agent steps (whole episodes), and the
    metrics of its last update."""
    agent = SugarlAgent(2, size, cfg, seed=seed)
    replay = ReplayBuffer.for_agent(cfg, (size, size), 2, seed=seed)
    rng, metrics = np.random.default_rng(seed + 1), {}
    while agent.step < steps:
        metrics = run_episodes(agent, env, 1, replay, rng=rng, **loop)["metrics"] or metrics
    return agent, metrics
