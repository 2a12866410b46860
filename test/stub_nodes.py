"""A process for launcher tests, run as a node module; its node name says what it does:
`fail` exits with code 3, `stubborn` ignores SIGINT and SIGTERM (only SIGKILL stops it), `parent` starts
a child that ignores both (and prints its pid), `slow` takes 1 s to stop on SIGINT, `patient` 7 s and
`recorder` none (each prints when it stopped), others idle. `NODE` is a real rclpy node for containers."""
import os
import signal
import subprocess
import sys
import time

from rclpy.node import Node


class SayNode(Node):
    """Declares `word` (refusing 'bad') and logs its name, namespace, word, process and sim-time setting."""

    def __init__(self, **kwargs) -> None:
        super().__init__("say", **kwargs)
        word = self.declare_parameter("word", "").value
        if word == "bad":
            raise ValueError("parameter word must not be 'bad'")
        self.get_logger().info(f"{self.get_namespace()}/{self.get_name()} says {word} in pid {os.getpid()} "
                               f"with use_sim_time {self.get_parameter('use_sim_time').value}")


NODE = SayNode

if __name__ == "__main__":
    name = next((a.split(":=", 1)[1] for a in sys.argv if a.startswith("__node:=")), "idle")
    if name == "fail":
        print("failing on purpose", flush=True)
        sys.exit(3)
    if name == "parent":
        child = subprocess.Popen([sys.executable, "-c", "import signal, time; signal.signal(2, signal.SIG_IGN); "
                                  "signal.signal(15, signal.SIG_IGN); print('ready', flush=True); time.sleep(300)"],
                                 stdout=subprocess.PIPE, text=True)
        child.stdout.readline()          # its handlers are in place
        print(f"child {child.pid}", flush=True)
    if name == "stubborn":
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if name in ("slow", "patient", "recorder"):
        def stop(*_) -> None:
            time.sleep({"slow": 1.0, "patient": 7.0}.get(name, 0.0))
            print(f"{name} stopped at {time.monotonic():.3f}", flush=True)
            sys.exit(0)
        signal.signal(signal.SIGINT, stop)
    print(f"{name} up", flush=True)
    while True:
        time.sleep(0.1)
