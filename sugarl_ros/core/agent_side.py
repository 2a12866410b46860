"""What the policy's and the trainer's configs share (pure): the agent family and the backend, each chosen
by one registry lookup, and the spaces the family builds its agent from."""
from __future__ import annotations

from dataclasses import dataclass

from sugarl_ros.core import agents, backends
from sugarl_ros.core.spaces import Spaces


@dataclass(frozen=True)
class AgentSide:
    """What the policy's and the trainer's configs share: the agent family and its config, the backend and
    its settings (the bridge's parameters under the bridge's names, so one block of parameters feeds the
    bridge, the policies and the trainer)."""

    @property
    def family(self):
        """The agent family in use (`sugarl_ros.core.agents.base.AgentFamily`)."""
        return agents.family(self.agent_family)

    @property
    def agent(self):
        """The config of the agent family in use."""
        return self.family.settings(self.families)

    @property
    def backend_name(self) -> str:
        return self.backend or self.family.default_backend

    @property
    def backend_settings(self):
        return backends.backend(self.backend_name).settings(self.backends)

    @property
    def spaces(self) -> Spaces:
        """The spaces the backend declares (sizes it leaves open: None)."""
        return backends.backend(self.backend_name).spaces(self.backend_settings)

    def check_agent_side(self) -> None:
        """ValueError naming the parameter: an unknown family or backend, or a family config that cannot
        learn on the backend's spaces."""
        family = self.family
        backends.backend(self.backend_name)
        family.check(self.agent, self.spaces)
