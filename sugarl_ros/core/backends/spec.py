"""What a simulator backend is to the agent side (pure): the interface the policy, the trainer and the
tools use, so that none of them names a backend.

A backend has two halves, one per layer (DESIGN.md "Layout": nothing below `sugarl_ros/tools` may import
`sim_bridge`):

- its spec, here in `sugarl_ros/core/backends/<name>.py`: its settings (a frozen dataclass, the
  `BackendSettings` field of its name), the spaces it declares to the agent families, how a policy
  sends it a sensory action (topic, message kind, payload: the bridge decodes the same payload), and
  its evaluation methods by id;
- its runtime, `sim_bridge/backends/<name>.py` (named by `runtime`): the simulator the bridge steps,
  what it publishes, how commands are validated and applied, and its evaluation loop.

Message kinds of the sensory command (the node shells turn payloads into messages and back):
"twist": geometry_msgs/Twist, payload ((linear x, y, z), (angular x, y, z)); "cell": std_msgs/UInt16,
payload the int.
"""
from __future__ import annotations

import numpy as np

from sugarl_ros.core.spaces import Spaces

SENSORY_KINDS = ("twist", "cell")


class BackendSpec:
    """One backend's agent-side half (a registry entry); subclasses override what raises here."""

    name = ""                          # the registry name (`backend`)
    settings_type: type = object       # its settings dataclass
    runtime = ""                       # "module:Class" of its simulator (the sim_bridge half)
    suite = ""                         # the module of its grids of runs for sugarl-sweep ('': none), e.g. sugarl-atari's
    eval_views: tuple[str, ...] = ()   # the evaluation methods by id: "learned" (the agent's own), then the baselines'
    description = ""                   # one line for --help and the README

    def settings(self, settings) -> object:
        """This backend's settings in a BackendSettings (a backend registered without a field there runs on
        its defaults)."""
        return getattr(settings, self.name, None) or self.settings_type()

    def spaces(self, settings) -> Spaces:
        """The spaces it declares (sizes its settings leave open are None); ValueError names a bad setting."""
        raise NotImplementedError

    def step_duration(self, settings) -> float:
        """Seconds of sim (or game) time per agent step."""
        raise NotImplementedError

    def sensory_topics(self, settings) -> dict[str, str]:
        """The topics a sensory command may travel on (relative to the group) and their message kinds: the
        bridge listens to all of them (rejecting, by name, a kind its mode cannot use), a policy publishes
        on the one `sensory_command` names."""
        return {"camera/cmd_vel": "twist"}

    def sensory_command(self, sensory: np.ndarray, settings, step_s: float | None = None) -> tuple[str, object]:
        """(topic, payload) that asks the bridge for this sensory action of an agent; a rate is scaled for
        one step of `step_s` seconds (None: the backend's own step; a deployed policy's 1/rate_hz)."""
        raise NotImplementedError

    def image_size(self, settings) -> tuple[int, int] | None:
        """(width, height) of the images its settings say are published (by the bridge, or a camera adapter
        given the same settings); None where they leave it open."""
        return None

    def describe(self, settings) -> str:
        """What a node logs at start about the scene it runs or learns on."""
        return self.name

    profiles: tuple[str, ...] = ()     # named sets of settings (a launch config's `profile`), e.g. ours | paper

    def profile_parameters(self, name: str) -> dict[str, object]:
        """The ROS parameters (shared-block names) of a profile; ValueError for one this backend has not."""
        raise ValueError(f"backend {self.name} has no profile {name!r}" + (f" (its profiles: {', '.join(self.profiles)})"
                                                                            if self.profiles else " (it has none)"))
