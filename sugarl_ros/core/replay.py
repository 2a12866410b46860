"""Replay of uint8 single frames; PVM stacks and n-step targets are rebuilt at sample time.

Observation i of the stream is stored once, with what happened after it: the motor and sensory
action taken at i, the env reward of step i -> i+1, and whether that step terminated or truncated
the episode. A 100k buffer of 84x84 RGB takes ~2.1 GB (the reference code's float32 stacks: ~51 GB).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sugarl_ros.core.config import AgentConfig


@dataclass
class Batch:
    """A sampled batch (numpy). B = frame_stack, n = n_step, N = batch size."""

    obs: np.ndarray            # (N, B, 3, H, W) uint8 frames t-B+1..t, zero before the episode start
    next_obs: np.ndarray       # (N, B, 3, H, W) uint8 frames ending at t+n' (n' = steps actually taken)
    motor: np.ndarray          # (N, m) motor action at t
    sensory: np.ndarray        # (N, 5) sensory action at t
    rewards: np.ndarray        # (N, n) env rewards r_t..r_{t+n-1}, zero past the episode end
    step_mask: np.ndarray      # (N, n) 1 where step t+k exists in the episode
    seq_frames: np.ndarray     # (N, n+1, 3, H, W) single frames o_t..o_{t+n} (zero past the end), for r_sugarl
    seq_motor: np.ndarray      # (N, n, m) motor actions a_t..a_{t+n-1}
    steps: np.ndarray          # (N,) n' = steps actually taken (the target bootstraps gamma^n' V(o_{t+n'}))
    bootstrap: np.ndarray      # (N,) bool: no true terminal inside the n' steps (a time limit bootstraps)
    step_index: np.ndarray | None = None       # (N,) agent step of o_t inside its episode (0 = first obs)
    next_step_index: np.ndarray | None = None  # (N,) the same of o_{t+n'}
    obs_depth: np.ndarray | None = None       # (N, B, H, W) for the reproject PVM modes
    obs_pose: np.ndarray | None = None        # (N, B, 4, 4)
    next_depth: np.ndarray | None = None
    next_pose: np.ndarray | None = None
    seq_depth: np.ndarray | None = None       # (N, n+1, H, W) depth of o_t..o_{t+n}
    seq_pose: np.ndarray | None = None        # (N, n+1, 4, 4)


class ReplayBuffer:
    """Ring buffer of single frames with episode bookkeeping.

    It holds no discount: a batch says how many steps n' each target spans and whether it bootstraps,
    and the agent applies its own gamma (one source). Build it with `for_agent` so its memory length,
    n, capacity and batch size are the agent's.
    """

    def __init__(self, capacity: int, frame_shape: tuple[int, int], motor_dim: int, sensory_dim: int = 5,
                 frame_stack: int = 3, n_step: int = 3, store_geometry: bool = False,
                 seed: int | None = None, batch_size: int = 256) -> None:
        if capacity <= frame_stack + n_step:
            raise ValueError(f"replay capacity {capacity} must exceed frame_stack + n_step")
        h, w = frame_shape
        self.capacity, self.frame_stack, self.n_step, self.batch_size = capacity, frame_stack, n_step, batch_size
        self.frames = np.zeros((capacity, 3, h, w), np.uint8)
        self.motor = np.zeros((capacity, motor_dim), np.float32)
        self.sensory = np.zeros((capacity, sensory_dim), np.float32)
        self.reward = np.zeros(capacity, np.float32)
        self.terminated = np.zeros(capacity, bool)   # step i -> i+1 ended the episode in a true terminal
        self.truncated = np.zeros(capacity, bool)    # step i -> i+1 hit the time limit
        self.has_action = np.zeros(capacity, bool)   # an action was taken at i (false for a last obs)
        self.episode = np.full(capacity, -1, np.int64)
        self.episode_step = np.zeros(capacity, np.int32)  # agent step of the observation inside its episode
        self.depth = np.zeros((capacity, h, w), np.float16) if store_geometry else None
        self.pose = np.zeros((capacity, 4, 4), np.float32) if store_geometry else None
        self.total = 0          # observations ever added; slot = index % capacity
        self._episode = -1
        self._open = False
        self.rng = np.random.default_rng(seed)

    @classmethod
    def for_agent(cls, cfg: AgentConfig, frame_shape: tuple[int, int], motor_dim: int,
                  seed: int | None = None) -> "ReplayBuffer":
        """The replay an agent with this config learns from (geometry stored for the reproject modes)."""
        return cls(cfg.replay_size, frame_shape, motor_dim, frame_stack=cfg.frame_stack, n_step=cfg.n_step,
                   store_geometry=cfg.pvm_mode.startswith("reproject"), seed=seed, batch_size=cfg.batch_size)

    @property
    def nbytes(self) -> int:
        arrays = [self.frames, self.motor, self.sensory, self.reward, self.terminated, self.truncated,
                  self.has_action, self.episode, self.depth, self.pose]
        return sum(a.nbytes for a in arrays if a is not None)

    def __len__(self) -> int:
        return min(self.total, self.capacity)

    def add_first(self, frame: np.ndarray, depth: np.ndarray | None = None, pose: np.ndarray | None = None,
                  episode_step: int = 0) -> None:
        """First observation of an episode (HxWx3 uint8); `episode_step` > 0 when a recording began mid-episode."""
        self._episode += 1
        self._open = True
        self._write(frame, depth, pose, episode_step)

    def add_step(self, motor: np.ndarray, sensory: np.ndarray, reward: float, next_frame: np.ndarray,
                 terminated: bool, truncated: bool, depth: np.ndarray | None = None, pose: np.ndarray | None = None) -> None:
        """The action taken at the latest observation, its outcome, and the next observation."""
        if not self._open:
            raise RuntimeError("add_step() needs add_first() of an open episode")
        i = (self.total - 1) % self.capacity
        self.motor[i], self.sensory[i], self.reward[i] = motor, sensory, reward
        self.terminated[i], self.truncated[i], self.has_action[i] = terminated, truncated, True
        self._write(next_frame, depth, pose, self.episode_step[i] + 1)
        self._open = not (terminated or truncated)

    def _write(self, frame, depth, pose, episode_step: int) -> None:
        i = self.total % self.capacity
        self.episode_step[i] = episode_step
        self.frames[i] = np.asarray(frame, np.uint8).transpose(2, 0, 1)
        self.has_action[i] = self.terminated[i] = self.truncated[i] = False
        self.reward[i] = 0.0
        self.episode[i] = self._episode
        if self.depth is not None:
            self.depth[i] = 0 if depth is None else depth
            self.pose[i] = np.eye(4) if pose is None else pose
        self.total += 1

    def valid_indices(self) -> np.ndarray:
        """Stream indices t whose n-step future is stored (n observations ahead, or the episode's end before
        that) and whose B-1 frames of history are still stored (in a full ring, the oldest observations of an
        episode that began before the overwritten part are left out rather than given a zero-filled history
        that would pass for an episode start)."""
        first = max(0, self.total - self.capacity)
        t = np.arange(first, self.total)
        ok = self.has_action[t % self.capacity].copy()
        ok &= np.minimum(self.episode_step[t % self.capacity], self.frame_stack - 1) <= t - first
        for k in range(self.n_step):
            ahead = t + k + 1
            inside = ahead < self.total
            slot = np.minimum(ahead, self.total - 1) % self.capacity
            same = inside & (self.episode[slot] == self.episode[t % self.capacity])
            # step t+k must have its next observation stored, unless the episode ended at an earlier step
            ended_before = self._ended_within(t, k)
            ok &= same | ended_before
        return t[ok]

    def _ended_within(self, t: np.ndarray, k: int) -> np.ndarray:
        """The episode ended at one of the steps t..t+k-1 (so step t+k is not needed)."""
        ended = np.zeros(t.shape, bool)
        for j in range(k):
            slot = np.minimum(t + j, self.total - 1) % self.capacity
            ended |= (t + j < self.total) & (self.terminated[slot] | self.truncated[slot])
        return ended

    def sample(self, batch_size: int | None = None) -> Batch:
        """A uniform batch (of the configured batch size unless given) of valid transitions."""
        valid = self.valid_indices()
        if len(valid) == 0:
            raise RuntimeError("replay has no transition with a stored n-step future yet")
        return self.gather(self.rng.choice(valid, batch_size or self.batch_size))

    def gather(self, t: np.ndarray) -> Batch:
        """Build the batch of stream indices t (all valid)."""
        n, cap = self.n_step, self.capacity
        rewards = np.zeros((len(t), n), np.float32)
        mask = np.zeros((len(t), n), np.float32)
        seq_motor = np.zeros((len(t), n, self.motor.shape[1]), np.float32)
        alive = np.ones(len(t), bool)       # step t+k still inside the episode
        boot = np.ones(len(t), bool)         # the target bootstraps (no true terminal inside)
        steps = np.zeros(len(t), np.int64)   # n' = steps actually taken
        for k in range(n):
            slot = (t + k) % cap
            rewards[:, k] = np.where(alive, self.reward[slot], 0.0)
            seq_motor[:, k] = np.where(alive[:, None], self.motor[slot], 0.0)
            mask[:, k] = alive
            steps += alive
            boot &= ~(alive & self.terminated[slot])
            alive &= ~(self.terminated[slot] | self.truncated[slot])
        seq_idx = t[:, None] + np.arange(n + 1)[None]
        seq_keep = seq_idx <= (t + steps)[:, None]
        seq_slots = np.minimum(seq_idx, self.total - 1) % cap
        seq = self.frames[seq_slots]
        seq[~seq_keep] = 0
        batch = Batch(obs=self._stack(t), next_obs=self._stack(t + steps), motor=self.motor[t % cap],
                      sensory=self.sensory[t % cap], rewards=rewards, step_mask=mask, seq_frames=seq,
                      seq_motor=seq_motor, steps=steps, bootstrap=boot, step_index=self.episode_step[t % cap],
                      next_step_index=self.episode_step[(t + steps) % cap])
        if self.depth is not None:
            batch.obs_depth, batch.obs_pose = self._geometry(t)
            batch.next_depth, batch.next_pose = self._geometry(t + steps)
            batch.seq_depth = self.depth[seq_slots].astype(np.float32)
            batch.seq_depth[~seq_keep] = 0.0
            batch.seq_pose = self.pose[seq_slots]
        return batch

    def _history(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Stream indices t-B+1..t (N,B) and whether each is in t's episode."""
        idx = t[:, None] + np.arange(-self.frame_stack + 1, 1)[None]
        same = (idx >= max(0, self.total - self.capacity)) & \
               (self.episode[np.maximum(idx, 0) % self.capacity] == self.episode[t % self.capacity][:, None])
        return np.maximum(idx, 0) % self.capacity, same

    def _stack(self, t: np.ndarray) -> np.ndarray:
        slots, same = self._history(t)
        frames = self.frames[slots]
        frames[~same] = 0
        return frames

    def _geometry(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        slots, same = self._history(t)
        depth = self.depth[slots].astype(np.float32)
        depth[~same] = 0.0
        pose = self.pose[slots]
        return depth, pose
