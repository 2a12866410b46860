"""What the policy node decides (pure: no rclpy): acting, the agent-step counter, checkpoint reloads.

One `PolicyCore.act` call per observation, never two for one stamp. In `train` mode it is an agent
step of the agent family's exploration (SUGARL-DrQ: uniform before `learning_starts`, then mean +
N(0, std^2) noise on the std schedule; SUGARL-DQN: epsilon-greedy, a coin per head) and the step
counter, which drives it, is kept in `state_file` so a restarted (respawned) policy goes on where it
stopped. In `eval` mode it acts greedily (the means; the best Q values; SUGARL-SAC samples its actor, as the
reference does, unless sac_greedy_eval) and counts nothing. `deploy` mode (a real camera, DESIGN.md "On a
real camera") acts as `eval` does, with N(0, deploy_noise^2) added to continuous actions, from a
checkpoint loaded and checked at start (`PolicyCore.deploy`: its family, image size and PVM must be what
the camera adapter and the pvm node send); the camera's rates are scaled for a step of 1/rate_hz.

The agent is built at the first observation, by its family (`sugarl_ros.core.agents`), from the
spaces its backend declares (`sugarl_ros.core.backends`) with the sizes they leave open taken from
that observation and `motor_dim`; what the sensory action becomes on the wire is the backend's too.
"""
from __future__ import annotations

import os
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np
import torch

from sugarl_ros.core import agents, backends, params
from sugarl_ros.core.agent_side import AgentSide
from sugarl_ros.core.checkpoints import CheckpointError
from sugarl_ros.core.checks import InputRejected, Rejections
from sugarl_ros.core.durable import CounterFile
from sugarl_ros.core.spaces import Box

MODES = ("train", "eval", "deploy")
DEVICES = ("auto", "cpu", "cuda")


@dataclass(frozen=True)
class PolicyConfig(AgentSide):
    """Everything the policy node is configured with; its ROS parameters are these fields, flattened
    (the agent's and the backend's fields keep their own names, so one YAML block can feed the bridge,
    the policy and the trainer)."""

    agent_family: str = "drq"          # the agent family (sugarl_ros.core.agents): drq (SUGARL-DrQ) | dqn (SUGARL-DQN) | sac (SUGARL-SAC)
    families: agents.FamilyConfigs = field(default_factory=agents.FamilyConfigs, metadata={"prefix": ""})  # every family's config
    backend: str = ""                  # the bridge's backend (sugarl_ros.core.backends); '': the family's own
    backends: backends.BackendSettings = field(default_factory=backends.BackendSettings, metadata={"prefix": ""})  # as the bridge
    mode: str = "train"                # train: DrQ-v2 exploration, counts agent steps | eval: mean actions | deploy: a real camera
    deploy_noise: float = 0.0          # deploy: std of Gaussian noise on the (normalised, continuous) mean actions (0: greedy)
    rate_hz: float = 0.0               # deploy: the camera adapter's rate; rates are scaled for a step of 1/rate_hz (0: the backend's step)
    motor_topic: str = "motor/command"  # where the motor action goes ('' : not published: a camera-only rig)
    checkpoint: str = ""               # checkpoint to act with ('' : fresh weights); one not written yet is waited for
    watch_checkpoint: bool = True      # reload `checkpoint` when its file changes (besides the announcements)
    checkpoint_topic: str = "/trainer/checkpoint"  # where the trainer announces new checkpoints
    announce_from: str = ""            # announced checkpoints are loaded only from this directory ('': checkpoint's, any without one)
    device: str = "auto"               # auto (cuda when present) | cpu | cuda
    torch_threads: int = 1             # CPU threads of torch (1: the graph's other processes need the cores; 0: torch's choice)
    seed: int = 0                      # seed of the networks' init and the exploration noise
    motor_dim: int = 7                 # motor action size where the backend leaves it open (robosuite: its controller's; Panda OSC_POSE: 7)
    state_file: str = ""               # where the agent-step counter survives restarts ('' : not kept)
    min_command_subscribers: int = 1   # act only while motor/command has this many subscribers (2: bridge + recorder)
    recorded_topic: str = ""           # answer a step only once the recorder has it (its stamp here; '' : do not wait)
    max_due_updates: int = -1          # wait while the trainer owes more updates than this or is not heard yet (-1: never; 0: alternate)
    due_topic: str = "/trainer/due"    # where the trainer publishes the updates it owes

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"parameter mode must be one of {MODES}, got {self.mode!r}")
        self.check_agent_side()
        if self.device not in DEVICES:
            raise ValueError(f"parameter device must be one of {DEVICES}, got {self.device!r}")
        if self.motor_dim < 1 or self.min_command_subscribers < 0 or self.torch_threads < 0 or self.max_due_updates < -1:
            raise ValueError("parameters motor_dim must be >= 1, min_command_subscribers and torch_threads >= 0, "
                             "max_due_updates >= -1")
        if not (self.deploy_noise >= 0 and self.rate_hz >= 0):
            raise ValueError(f"parameters deploy_noise and rate_hz must be >= 0, got {self.deploy_noise}, {self.rate_hz}")
        if self.min_command_subscribers and not self.motor_topic:
            raise ValueError("parameter min_command_subscribers counts motor/command's subscribers: give 0 where "
                             "motor_topic is '' (nothing is published there)")

    @property
    def first_update(self) -> int:
        """The agent step at which the trainer's first update falls due (the family's schedule)."""
        return self.family.first_update(self.agent)

    def sensory_command(self, sensory: np.ndarray) -> tuple[str, object]:
        """(topic, payload) of a sensory action on the backend's wire (`BackendSpec.sensory_command`; deployed at
        `rate_hz`, rates for one step of 1/rate_hz)."""
        step_s = 1.0 / self.rate_hz if self.mode == "deploy" and self.rate_hz else None
        return backends.backend(self.backend_name).sensory_command(sensory, self.backend_settings, step_s)

    @property
    def sensory_topics(self) -> dict[str, str]:
        return backends.backend(self.backend_name).sensory_topics(self.backend_settings)


TRAINER_QUIET = 5.0   # s without a /trainer/due message after which a trainer holds nobody back


def trainer_hold(cfg: PolicyConfig, step: int, due: int, heard_at: float | None, now: float) -> str:
    """Why the trainer's schedule holds the next action back ('' : it does not), with `max_due_updates` >= 0.

    The policy waits while the trainer owes more than `max_due_updates` updates. Past `learning_starts`,
    where the first update falls due, it also waits until it has heard the trainer at all (`heard_at`
    None), so a trainer that is still starting is not outrun; a trainer heard once and then quiet for
    TRAINER_QUIET s holds nobody back (it may have crashed: collection goes on)."""
    if cfg.max_due_updates < 0:
        return ""
    if heard_at is None:
        if step < cfg.first_update:
            return ""
        return (f"nothing heard on {cfg.due_topic} yet, at agent step {step} (max_due_updates {cfg.max_due_updates} "
                "keeps collection on the trainer's schedule: is the trainer up?)")
    if now - heard_at < TRAINER_QUIET and due > cfg.max_due_updates:
        return f"the trainer owes {due} updates (max_due_updates {cfg.max_due_updates})"
    return ""


def params_yaml() -> str:
    return params.ros_params_yaml(PolicyConfig, "policy_node", "python -m sugarl_ros.core.policy > config/policy_node.yaml")


class PolicyCore:
    """An agent that answers observations, one action per stamp; see the module docstring."""

    def __init__(self, cfg: PolicyConfig) -> None:
        self.cfg = cfg
        self.device = None if cfg.device == "auto" else cfg.device
        if cfg.torch_threads:   # batch-1 acting gains little from threads, and spinning threads slow the bridge
            torch.set_num_threads(cfg.torch_threads)
        if self.device == "cuda" and not torch.cuda.is_available():
            raise ValueError("parameter device is cuda, but no CUDA device is available")
        self.family = cfg.family
        self.agent = None                              # built at the first observation (its size)
        self._counter = CounterFile(cfg.state_file, ("agent_step",), "delete it to count steps from 0") \
            if cfg.state_file else None
        self.step = self._load_state()                 # agent steps taken (train mode)
        self.answered: OrderedDict[int, tuple[np.ndarray, np.ndarray]] = OrderedDict()
        self.checkpoint: str = ""                      # the checkpoint in use ('' : fresh weights)
        self.checkpoint_step = 0
        # loaded before the next action; one that does not exist yet (a trainer will write it) is watched for
        self.pending_checkpoint: str = cfg.checkpoint if cfg.checkpoint and os.path.exists(cfg.checkpoint) else ""
        self._mtime: float | None = None
        self.rejections = Rejections()                 # input refused (by kind), on /diagnostics

    # --- the step counter ------------------------------------------------------------------------
    def _load_state(self) -> int:
        state = self._counter.load() if self._counter else None
        return state["agent_step"] if state else 0

    def _save_state(self) -> None:
        """The agent-step counter, overwritten in place each step (`durable.CounterFile`)."""
        if self._counter:
            self._counter.save(agent_step=self.step)

    # --- checkpoints ------------------------------------------------------------------------------
    @property
    def announce_dir(self) -> str:
        """The directory announced checkpoints must be in ('' : any), see `announce_from`."""
        folder = self.cfg.announce_from or (os.path.dirname(os.path.abspath(self.cfg.checkpoint)) if self.cfg.checkpoint else "")
        return os.path.realpath(folder) if folder else ""

    def announce(self, path: str) -> None:
        """A new checkpoint to use from the next action on; `InputRejected` for a path outside `announce_dir`
        (another run's, or anything at all a foreign node names)."""
        folder = self.announce_dir
        if folder and os.path.dirname(os.path.realpath(path)) != folder:
            raise InputRejected("checkpoint_outside_run", f"checkpoint announced at {path!r} is not in {folder} "
                                                          "(announce_from): not loaded")
        self.pending_checkpoint = path

    def checkpoint_changed(self) -> bool:
        """The watched checkpoint file was rewritten since it was loaded (it is then loaded next)."""
        path = self.checkpoint or self.cfg.checkpoint
        if not self.cfg.watch_checkpoint or not path:
            return False
        try:
            mtime = os.stat(path).st_mtime_ns
        except OSError:
            return False
        if mtime != self._mtime and not self.pending_checkpoint:   # rewritten, or written for the first time
            self.pending_checkpoint = path
            return True
        return False

    def _load_pending(self) -> str | None:
        """Load the pending checkpoint into the agent; returns a line to log, or raises CheckpointError
        (the previous weights stay in use)."""
        path, self.pending_checkpoint = self.pending_checkpoint, ""
        if not path:
            return None
        mtime = os.stat(path).st_mtime_ns if os.path.exists(path) else None
        self.checkpoint_step = self.family.load_acting(self.agent, path)
        self.checkpoint, self._mtime = path, mtime
        return f"loaded checkpoint {path} (trained to agent step {self.checkpoint_step}); used from agent step {self.step} on"

    # --- deploying ----------------------------------------------------------------------------------
    def deploy(self) -> str:
        """Deploy mode: build the agent from `checkpoint` now, not at the first observation, and check it
        against what the camera adapter and the pvm node send: the agent family, the image size the backend's
        settings give and the PVM (mode, frames). Returns the line to log; CheckpointError or ValueError names
        the reason a checkpoint is refused."""
        cfg = self.cfg
        path = cfg.checkpoint
        if not path or not os.path.exists(path):
            raise CheckpointError(f"deploy mode needs an existing checkpoint: parameter checkpoint is {path!r}")
        found = agents.family_of_checkpoint(path)
        if found is not self.family:
            raise CheckpointError(f"checkpoint {path} is a {found.title} agent (agent_family {found.name}); this policy "
                                  f"runs {self.family.title} (agent_family {self.family.name})")
        agent = found.load(path, self.device)
        spaces = found.spaces_of(agent)
        size = backends.backend(cfg.backend_name).image_size(cfg.backend_settings)
        problems = [f"image {spaces.size}x{spaces.size}, the camera adapter sends {size[0]}x{size[1]} (image_width, "
                    "image_height)"] if size is not None and (spaces.size, spaces.size) != tuple(size) else []
        problems += [f"{name} {getattr(agent.cfg, name)!r}, the pvm node runs {getattr(cfg.agent, name)!r}"
                     for name in ("pvm_mode", "frame_stack") if getattr(agent.cfg, name) != getattr(cfg.agent, name)]
        if problems:
            raise CheckpointError(f"checkpoint {path} does not fit this deployment: {'; '.join(problems)}")
        if cfg.deploy_noise and not (isinstance(spaces.motor, Box) and isinstance(spaces.sensory, Box)):
            raise ValueError(f"parameter deploy_noise ({cfg.deploy_noise}) needs continuous actions; {found.title} has "
                             "discrete ones")
        self.agent, self.checkpoint = agent, path
        self.checkpoint_step = int(agent.step)
        self._mtime = os.stat(path).st_mtime_ns
        self.pending_checkpoint = ""
        self._rng = np.random.default_rng(cfg.seed)
        return (f"deploying checkpoint {path} ({found.title}, {spaces.size}x{spaces.size}, {agent.cfg.pvm_mode} PVM of "
                f"{agent.cfg.frame_stack}, trained to agent step {self.checkpoint_step})")

    # --- acting -----------------------------------------------------------------------------------
    def _build(self, obs: np.ndarray) -> None:
        cfg = self.cfg
        h, w = obs.shape[-2:]
        if h != w:
            raise ValueError(f"the agent's encoder needs square images, got {w}x{h}")
        spaces = cfg.spaces.completed(size=h, motor_size=cfg.motor_dim)
        self.family.check_observation(cfg.agent, spaces, obs.shape)
        self.agent = self.family.build(cfg.agent, spaces, self.device, cfg.seed)
        if self.step:   # a restarted policy must not replay the noise it already used: reseed by (seed, step)
            self.family.reseed(self.agent, cfg.seed, self.step)

    def act(self, stamp: int, obs: np.ndarray, episode_step: int) -> tuple[np.ndarray, np.ndarray, list[str]]:
        """The actions answering observation `stamp` as float32 arrays (`AgentFamily.act`: continuous actions
        in [-1, 1], or a discrete action's index as the one value), and lines to log.

        Loads a pending checkpoint first (a bad one is reported and the old weights act). Raises
        ValueError for a stamp already answered or an observation the agent cannot take."""
        if stamp in self.answered:
            raise ValueError(f"observation {stamp} was already answered")
        if self.agent is None:
            self._build(obs)
        log = []
        try:
            line = self._load_pending()
            if line:
                log.append(line)
        except (CheckpointError, OSError) as exc:
            line = self.rejections.said(InputRejected("checkpoint_unloadable", f"{exc}; the previous weights act on"))
            if line:
                log.append(line)
        train = self.cfg.mode == "train"
        # the schedule follows the further of this policy's steps and the steps the checkpoint was trained on
        self.agent.step = max(self.step, self.checkpoint_step) if train else self.step
        motor, sensory = self.family.act(self.agent, obs, train, episode_step)
        if self.cfg.mode == "deploy" and self.cfg.deploy_noise:
            motor = np.clip(motor + self._rng.normal(0.0, self.cfg.deploy_noise, motor.shape), -1, 1).astype(np.float32)
            sensory = np.clip(sensory + self._rng.normal(0.0, self.cfg.deploy_noise, sensory.shape), -1, 1).astype(np.float32)
        if train:
            self.step += 1
            self._save_state()
        self.answered[stamp] = (motor, sensory)
        while len(self.answered) > 64:
            self.answered.popitem(last=False)
        return motor, sensory, log


if __name__ == "__main__":
    from sugarl_ros.core import policy   # the importable module (not __main__), so the header names it

    print(policy.params_yaml(), end="")
