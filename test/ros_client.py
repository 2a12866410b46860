"""The stack's SimClient bound to a test's private rclpy context."""
from sugarl_ros.ros.sim_client import SimClient


class GraphClient(SimClient):
    def __init__(self, context) -> None:
        super().__init__("test_client", context=context)

    def wait_first(self, timeout: float = 60.0) -> int:
        return self.wait_for_bridge(timeout)
