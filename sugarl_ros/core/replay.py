"""Replay of uint8 single frames; PVM stacks and n-step targets are rebuilt at sample time.

Observation i of the stream is stored once, with what happened after it: the motor and sensory
action taken at i, the env reward of step i -> i+1, and whether that step terminated or truncated
the episode. A 100k buffer of 84x84 RGB takes ~2.1 GB (the reference code's float32 stacks: ~51 GB).
"""
from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from sugarl_ros.core.config import AgentConfig


BLANK = -1   # a slot index meaning "no frame": zeros (before an episode start, past its end)


def fold_of(key: object) -> int:
    """The cross-fitting fold (0 or 1) of an episode: a fixed hash of its key (e.g. "actor_0/17"), so it
    is the same however and whenever the replay is rebuilt. Whole episodes share a fold: neighbouring
    steps look alike, and a model that trained on one would not be held out from the next."""
    return zlib.crc32(str(key).encode()) & 1


@dataclass
class Batch:
    """A sampled batch (numpy). B = frame_stack, n = n_step, N = batch size.

    Frames are not copied at sampling: the batch holds slot indices into the replay's frame store
    (BLANK where a zero frame belongs), and `obs`, `next_obs` and `seq_frames` gather them when read. The
    agent gathers the windows it trains on straight from the store in one copy (`gather_frames`). So a
    batch is a view of the live replay: use it before adding to the replay again (or copy its frames).
    """

    frame_store: np.ndarray    # the replay's frames (capacity + 1, C, H, W) uint8 (C: 3 RGB, 1 grey); the last slot zero
    obs_slots: np.ndarray      # (N, B) slots of the frames t-B+1..t (BLANK before the episode start)
    next_slots: np.ndarray     # (N, B) slots of the frames ending at t+n' (n' = steps actually taken)
    seq_slots: np.ndarray      # (N, n+1) slots of the single frames o_t..o_{t+n} (BLANK past the end), for r_sugarl
    motor: np.ndarray          # (N, m) motor action at t
    sensory: np.ndarray        # (N, 5) sensory action at t
    rewards: np.ndarray        # (N, n) env rewards r_t..r_{t+n-1}, zero past the episode end
    step_mask: np.ndarray      # (N, n) 1 where step t+k exists in the episode
    seq_motor: np.ndarray      # (N, n, m) motor actions a_t..a_{t+n-1}
    steps: np.ndarray          # (N,) n' = steps actually taken (the target bootstraps gamma^n' V(o_{t+n'}))
    bootstrap: np.ndarray      # (N,) bool: no true terminal inside the n' steps (a time limit bootstraps)
    step_index: np.ndarray | None = None       # (N,) agent step of o_t inside its episode (0 = first obs)
    next_step_index: np.ndarray | None = None  # (N,) the same of o_{t+n'}
    fold: np.ndarray | None = None             # (N,) cross-fitting fold (0/1) of each transition's episode
    depth_store: np.ndarray | None = None      # (capacity + 1, H, W) float16, for the reproject PVM modes
    pose_store: np.ndarray | None = None       # (capacity + 1, 4, 4) float32 (reproject modes, inverse_stabilise)

    def __len__(self) -> int:
        return len(self.motor)

    def gather_frames(self, slots: np.ndarray) -> np.ndarray:
        """Frames (..., 3, H, W) uint8 at these slots (any shape; BLANK gives zeros): one copy."""
        return self.frame_store[slots]

    def gather_geometry(self, slots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Depth (..., H, W) float32 and poses (..., 4, 4) at these slots (BLANK: zero depth, identity)."""
        if self.depth_store is None:
            raise ValueError("this replay stores no geometry (build it for a reproject PVM mode)")
        return self.depth_store[slots].astype(np.float32), self.pose_store[slots]

    def gather_poses(self, slots: np.ndarray) -> np.ndarray:
        """Camera poses (..., 4, 4) world_from_optical at these slots (BLANK: identity)."""
        if self.pose_store is None:
            raise ValueError("this replay stores no camera poses (build it for inverse_stabilise or a reproject PVM mode)")
        return self.pose_store[slots]

    # the gathered views, for readers that want arrays (tests, tools)
    obs = property(lambda self: self.gather_frames(self.obs_slots), doc="(N, B, 3, H, W) frames t-B+1..t")
    next_obs = property(lambda self: self.gather_frames(self.next_slots), doc="(N, B, 3, H, W) ending at t+n'")
    seq_frames = property(lambda self: self.gather_frames(self.seq_slots), doc="(N, n+1, 3, H, W) o_t..o_{t+n}")
    obs_depth = property(lambda self: self.gather_geometry(self.obs_slots)[0] if self.depth_store is not None else None)
    obs_pose = property(lambda self: self.gather_geometry(self.obs_slots)[1] if self.depth_store is not None else None)
    seq_depth = property(lambda self: self.gather_geometry(self.seq_slots)[0] if self.depth_store is not None else None)
    seq_pose = property(lambda self: self.gather_geometry(self.seq_slots)[1] if self.depth_store is not None else None)


class ReplayBuffer:
    """Ring buffer of single frames with episode bookkeeping.

    It holds no discount: a batch says how many steps n' each target spans and whether it bootstraps,
    and the agent applies its own gamma (one source). Build it with `for_agent` so its memory length,
    n, capacity and batch size are the agent's.

    Layout: frames are stored channel-first (3, H, W). A sampled frame is copied twice on its way to
    the encoder: once from the store into the batch's windows (`Batch.gather_frames`, whole frames:
    memcpy speed), once by the random shift, the copy that augmentation must make anyway, which also
    writes the channels_last layout the convolutions read. Channel-first storage is what makes that
    one gather cheap for a stack of B frames: the 3B channels of a pixel are one evenly strided axis
    (an HWC store splits them into (B, 3) and the same gather took 2.9-3.6x as long; `bench/update.py`
    measures both).
    """

    def __init__(self, capacity: int, frame_shape: tuple[int, int], motor_dim: int, sensory_dim: int = 5,
                 frame_stack: int = 3, n_step: int = 3, store_geometry: bool = False,
                 seed: int | None = None, batch_size: int = 256, store_poses: bool = False, channels: int = 3) -> None:
        if capacity <= frame_stack + n_step:
            raise ValueError(f"replay capacity {capacity} must exceed frame_stack + n_step")
        h, w = frame_shape
        self.capacity, self.frame_stack, self.n_step, self.batch_size = capacity, frame_stack, n_step, batch_size
        # one spare slot at the end stays zero: BLANK (-1) indexes it
        self.frames = np.zeros((capacity + 1, channels, h, w), np.uint8)   # channels: 3 RGB, 1 grey (Atari)
        self.motor = np.zeros((capacity, motor_dim), np.float32)
        self.sensory = np.zeros((capacity, sensory_dim), np.float32)
        self.reward = np.zeros(capacity, np.float32)
        self.terminated = np.zeros(capacity, bool)   # step i -> i+1 ended the episode in a true terminal
        self.truncated = np.zeros(capacity, bool)    # step i -> i+1 hit the time limit
        self.has_action = np.zeros(capacity, bool)   # an action was taken at i (false for a last obs)
        self.episode = np.full(capacity, -1, np.int64)
        self.episode_step = np.zeros(capacity, np.int32)  # agent step of the observation inside its episode
        self.fold = np.zeros(capacity, np.int8)           # cross-fitting fold of the observation's episode (fold_of)
        self.depth = np.zeros((capacity + 1, h, w), np.float16) if store_geometry else None
        self.pose = np.broadcast_to(np.eye(4, dtype=np.float32), (capacity + 1, 4, 4)).copy() \
            if store_geometry or store_poses else None
        self.total = 0          # observations ever added; slot = index % capacity
        self._episode = -1
        self._open = False
        self._fold = 0
        self.rng = np.random.default_rng(seed)

    @classmethod
    def for_agent(cls, cfg: AgentConfig, frame_shape: tuple[int, int], motor_dim: int,
                  seed: int | None = None, sensory_dim: int = 5, channels: int = 3) -> "ReplayBuffer":
        """The replay a SUGARL-DrQ agent with this config learns from (geometry stored for the reproject modes)."""
        return cls(cfg.replay_size, frame_shape, motor_dim, sensory_dim, frame_stack=cfg.frame_stack, n_step=cfg.n_step,
                   store_geometry=cfg.pvm_mode.startswith("reproject"), seed=seed, batch_size=cfg.batch_size,
                   store_poses=cfg.inverse_stabilise, channels=channels)

    @property
    def nbytes(self) -> int:
        arrays = [self.frames, self.motor, self.sensory, self.reward, self.terminated, self.truncated,
                  self.has_action, self.episode, self.depth, self.pose]
        return sum(a.nbytes for a in arrays if a is not None)

    def __len__(self) -> int:
        return min(self.total, self.capacity)

    def add_first(self, frame: np.ndarray, depth: np.ndarray | None = None, pose: np.ndarray | None = None,
                  episode_step: int = 0, key: object = None) -> None:
        """First observation of an episode (HxWx3 uint8); `episode_step` > 0 when a recording began mid-episode.
        `key` names the episode for its cross-fitting fold (`fold_of`; default: the replay's episode count)."""
        self._episode += 1
        self._open = True
        self._fold = fold_of(self._episode if key is None else key)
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
        self.frames[i] = np.asarray(frame, np.uint8).reshape(self.frames.shape[2:] + (-1,)).transpose(2, 0, 1)   # CHW: see ReplayBuffer
        self.has_action[i] = self.terminated[i] = self.truncated[i] = False
        self.reward[i] = 0.0
        self.episode[i] = self._episode
        self.fold[i] = self._fold
        if self.depth is not None:
            self.depth[i] = 0 if depth is None else depth
        if self.pose is not None:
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
        seq_slots = np.where(seq_idx <= (t + steps)[:, None], np.minimum(seq_idx, self.total - 1) % cap, BLANK)
        return Batch(frame_store=self.frames, obs_slots=self._history(t), next_slots=self._history(t + steps),
                     seq_slots=seq_slots, motor=self.motor[t % cap], sensory=self.sensory[t % cap], rewards=rewards,
                     step_mask=mask, seq_motor=seq_motor, steps=steps, bootstrap=boot,
                     step_index=self.episode_step[t % cap], next_step_index=self.episode_step[(t + steps) % cap],
                     fold=self.fold[t % cap].astype(np.int64),
                     depth_store=self.depth, pose_store=self.pose)

    def _history(self, t: np.ndarray) -> np.ndarray:
        """Slots (N, B) of the stream indices t-B+1..t; BLANK where one is not in t's episode."""
        idx = t[:, None] + np.arange(-self.frame_stack + 1, 1)[None]
        same = (idx >= max(0, self.total - self.capacity)) & \
               (self.episode[np.maximum(idx, 0) % self.capacity] == self.episode[t % self.capacity][:, None])
        return np.where(same, np.maximum(idx, 0) % self.capacity, BLANK)
