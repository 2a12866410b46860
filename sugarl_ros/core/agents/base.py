"""What an agent family is to the rest of the stack (pure): the interface the trainer, the policy,
sugarl-eval and the result tools use, so that none of them names a family.

A family is one module: its agent class and a subclass of `AgentFamily` registered in
`sugarl_ros.core.agents.FAMILIES`. Its config is a frozen dataclass with, besides its own fields,
`pvm_mode`, `frame_stack` (what the pvm node must fuse for it) and `sensory_policy` ("learned" or a
scripted camera). Its agent has:

- `step`, `updates` (counters a checkpoint keeps), `cfg`, `rng`, `intrinsics` (K or None: set by a
  trainer from the first bag that has camera_info), `backend` (the backend's name);
- `act(obs, explore, episode_step)` -> the family's native actions (`AgentFamily.act` makes them arrays),
  `updates_due()` (updates owed at `step`), `update(batch)` -> a metrics dict (`update_fields`);
- `save(path, replay=None)` (everything a resumed run needs) and `save_acting(path)` (what a policy
  needs), both atomic (`checkpoints.write`).
"""
from __future__ import annotations

import numpy as np

from sugarl_ros.core.spaces import Box, Spaces


class NoViewScore(ValueError):
    """The agent family has no score of recorded views (`AgentFamily.score_views`)."""


class AgentFamily:
    """One agent family (a registry entry): its config, how it is built from a backend's spaces, its
    checkpoints, and what its updates log. Subclasses override every method that raises here."""

    name = ""                          # the registry name (`agent_family`)
    title = ""                         # how results and logs name it, e.g. SUGARL-DrQ
    config_type: type = object         # its config dataclass
    default_backend = ""               # the backend a config without one means (`backend: ''`)
    formats: tuple[str, ...] = ()      # checkpoint format ids it reads (full, acting, and renamed old ones)
    update_fields: tuple[str, ...] = ()   # the columns of metrics/updates.csv, in order
    # learning-curve panels: ({metric column: label}, title), one subplot each
    plot_panels: tuple[tuple[dict[str, str], str], ...] = ()

    def settings(self, configs) -> object:
        """This family's config in a FamilyConfigs (its field named as the family; a family registered
        without one runs on its config's defaults)."""
        return getattr(configs, self.name, None) or self.config_type()

    def check(self, cfg, spaces: Spaces) -> None:
        """ValueError (naming the parameter) when this config cannot learn on these spaces."""
        raise NotImplementedError

    def build(self, cfg, spaces: Spaces, device: str | None, seed: int, intrinsics: np.ndarray | None = None):
        """A fresh agent for complete spaces (`Spaces.complete`)."""
        raise NotImplementedError

    def replay(self, agent, seed: int | None):
        """The replay buffer this agent samples its batches from."""
        raise NotImplementedError

    def fit(self, cfg, spaces: Spaces):
        """What a bag must fit to train this config on these spaces (`ingest.Fit`; sizes left open: from the
        first bag)."""
        from sugarl_ros.core.ingest import Fit

        view = spaces.view
        return Fit(None if spaces.size is None else (spaces.size, spaces.size),
                   spaces.motor.size if isinstance(spaces.motor, Box) else 1, channels=spaces.channels,
                   motor_actions=None if isinstance(spaces.motor, Box) else spaces.motor.n, view=view, spaces=spaces)

    def load(self, path, device: str | None = None, replay=None):
        """The agent of a full checkpoint (CheckpointError names the file and the reason); with `replay`,
        its sampling RNG too."""
        raise NotImplementedError

    def load_acting(self, agent, path) -> int:
        """Load the acting networks of a checkpoint (full or acting weights) into `agent`, nothing else;
        returns the agent step it was trained to. CheckpointError leaves `agent` unchanged."""
        raise NotImplementedError

    def spaces_of(self, agent) -> Spaces:
        """The spaces an agent (a checkpoint) was built for."""
        raise NotImplementedError

    def check_observation(self, cfg, spaces: Spaces, shape: tuple[int, ...]) -> None:
        """ValueError when a PVM observation of this (C, H, W) shape is not what this config takes."""

    def first_update(self, cfg) -> int:
        """The agent step at which the schedule's first update falls due."""
        raise NotImplementedError

    def act(self, agent, obs: np.ndarray, explore: bool, episode_step: int) -> tuple[np.ndarray, np.ndarray]:
        """One action for a PVM observation, as float32 arrays (motor, sensory): what motor/command and
        the sensory command carry (a discrete action is its index as the one value)."""
        motor, sensory = agent.act(obs, explore=explore, episode_step=episode_step)
        return np.atleast_1d(np.asarray(motor, np.float32)), np.atleast_1d(np.asarray(sensory, np.float32))

    def reseed(self, agent, seed: int, step: int) -> None:
        """A restarted policy at agent step `step` must not replay the exploration noise it already used."""
        agent.rng = np.random.default_rng([seed, step])

    def score_views(self, agent, episodes, batch_size: int = 256) -> list[tuple[int, float]]:
        """(stamp of o_t+1, r_sugarl of step t) of every scorable step of a bag's episodes, as an update
        would score it, training nothing (`sugarl-bag score`); NoViewScore where the family has no such score."""
        raise NoViewScore(f"agent family {self.name} ({self.title}) does not score recorded views")

    def reads(self, format_id: str | None) -> bool:
        return format_id in self.formats
