"""Dependencies run one way: node shells -> ROS helpers -> pure modules (DESIGN.md "Layout").

- every pure module imports in a fresh interpreter in which rclpy and the ROS message packages cannot
  be imported;
- the import graph of the project's files follows the layers and has no circle between packages
  (folders).
"""
import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("sugarl_ros", "sim_bridge")

# The layer of every project module, by module-name prefix (the longest prefix wins).
LAYERS = {
    "sugarl_ros.core": "pure",
    "sim_bridge": "pure",
    "sugarl_ros.ros": "ros_helper",
    "sim_bridge.node": "node_shell",
    "sugarl_ros.nodes": "node_shell",
    "sugarl_ros.tools": "tool",
    "sugarl_ros": "package",
}
# What each layer may import (besides itself).
ALLOWED = {
    "pure": {"pure", "package"},
    "ros_helper": {"ros_helper", "pure", "package"},
    "node_shell": {"node_shell", "ros_helper", "pure", "package"},
    "tool": {"tool", "ros_helper", "pure", "package"},
    "package": set(),
}
ROS_PREFIXES = ("rclpy", "rcl", "rmw", "rosidl", "ament", "rosbag2", "launch", "builtin_interfaces", "domain_coordinator")
ROS_SUFFIXES = ("_msgs", "_srvs", "_interfaces", "_actions")


def is_ros(top_level: str) -> bool:
    """A ROS 2 Python package (client library, rosidl/ament tooling, message packages)."""
    return top_level.startswith(ROS_PREFIXES) or top_level.endswith(ROS_SUFFIXES)


def modules() -> dict[str, Path]:
    """Project module name -> file, for every .py file of the two packages."""
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return found


def layer(module: str) -> str:
    best = max((p for p in LAYERS if module == p or module.startswith(p + ".")), key=len)
    return LAYERS[best]


def folder(module: str, known: dict[str, Path]) -> str:
    """The package (folder) a module lives in."""
    return module if known[module].name == "__init__.py" else module.rpartition(".")[0]


def imports(module: str, path: Path, known: dict[str, Path]) -> set[str]:
    """Project modules imported by a file (any import statement, also inside functions)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                pkg = folder(module, known).split(".")
                base = ".".join(pkg[: len(pkg) - node.level + 1] + ([base] if base else []))
            names = [base] + [f"{base}.{a.name}" for a in node.names]
        for name in names:
            while name and name not in known:
                name = name.rpartition(".")[0]
            if name and name != module:
                out.add(name)
    return out


def graph() -> dict[str, set[str]]:
    known = modules()
    return {m: imports(m, p, known) for m, p in known.items()}


def test_pure_modules_import_without_ros():
    pure = sorted(m for m in modules() if layer(m) == "pure")
    assert {"sugarl_ros.core.agents.drq", "sugarl_ros.core.agents.dqn", "sim_bridge.env", "sim_bridge.atari_env",
            "sim_bridge.backends.robosuite", "sim_bridge.backends.atari", "sugarl_ros.core.backends.atari"} <= set(pure)
    assert "sim_bridge.node" not in pure
    script = f"""
import importlib, importlib.abc, sys
def is_ros(top, prefixes={ROS_PREFIXES!r}, suffixes={ROS_SUFFIXES!r}):
    return top.startswith(prefixes) or top.endswith(suffixes)
class NoRos(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if is_ros(name.split(".")[0]):
            raise ImportError(f"{{name}} is not importable in this test")
sys.meta_path.insert(0, NoRos())
for name in {pure!r}:
    importlib.import_module(name)
loaded = sorted(m for m in sys.modules if is_ros(m.split(".")[0]))
assert not loaded, loaded
print(len({pure!r}), "pure modules imported without ROS")
"""
    result = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr


def external_imports(path: Path) -> set[str]:
    """Top-level names of every module a file imports, also inside functions."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            out.add(node.module.split(".")[0])
    return out


def test_pure_modules_import_no_ros_even_inside_functions():
    wrong = {m: sorted(n for n in external_imports(p) if is_ros(n)) for m, p in modules().items() if layer(m) == "pure"}
    assert not {m: n for m, n in wrong.items() if n}, wrong


def test_every_import_follows_the_layers():
    wrong = [f"{m} ({layer(m)}) imports {d} ({layer(d)})" for m, deps in graph().items() for d in deps
             if layer(d) != layer(m) and layer(d) not in ALLOWED[layer(m)]]
    assert not wrong, "\n".join(wrong)


def find_cycle(edges: dict[str, set[str]]) -> list[str] | None:
    """A cycle of a directed graph as [a, b, ..., a], or None."""
    state, path = {}, []

    def visit(node):
        state[node] = "open"
        path.append(node)
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == "open":
                return path[path.index(nxt):] + [nxt]
            if nxt not in state and (cycle := visit(nxt)):
                return cycle
        state[node] = "done"
        path.pop()
        return None

    for start in sorted(edges):
        if start not in state and (cycle := visit(start)):
            return cycle
    return None


def test_the_cycle_finder_finds_cycles():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"x": {"y"}, "y": {"y2"}, "y2": {"y"}}) == ["y", "y2", "y"]


def test_no_import_circle_between_packages():
    """Packages are folders (sugarl_ros.core, sugarl_ros.ros, sugarl_ros.tools, sim_bridge, ...): the
    Robosuite side uses the core and the ROS helpers, the tools use the Robosuite side, never back."""
    known = modules()
    edges = {}
    for m, deps in graph().items():
        for d in deps:
            a, b = folder(m, known), folder(d, known)
            if a != b and not b.startswith(a + ".") and not a.startswith(b + "."):
                edges.setdefault(a, set()).add(b)
    assert "sugarl_ros.core" in edges.get("sim_bridge", set()), "the package graph is read"
    cycle = find_cycle(edges)
    assert cycle is None, "import circle between packages: " + " -> ".join(cycle)


LEARNER = ("sugarl_ros.core.trainer", "sugarl_ros.core.policy", "sugarl_ros.core.agents.drq", "sugarl_ros.core.agents.dqn",
           "sugarl_ros.core.replay", "sugarl_ros.core.backends")
# the learner on a GPU machine has none of the simulators or ROS; image and plotting libraries load when used
NOT_ON_THE_LEARNER_PATH = ("rclpy", "robosuite", "mujoco", "ale_py", "cv2", "matplotlib", "tensorboard", "PIL")


def test_the_learners_import_path_needs_no_ros_simulator_image_or_plotting_library():
    """What `bench/gpu.sh` imports on a machine with a bare Python and torch: these packages are made
    unimportable, and the learner, the policy core and the registries import anyway (and load none of them)."""
    script = f"""
import importlib, sys
for name in {NOT_ON_THE_LEARNER_PATH!r}:   # as if not installed: import fails, find_spec gives None
    sys.modules[name] = None
for name in {LEARNER!r}:
    importlib.import_module(name)
from sugarl_ros.core import agents, backends
for name in backends.BACKENDS:
    backends.backend(name)
for name in agents.FAMILIES:
    agents.family(name)
loaded = sorted(m for m, module in sys.modules.items() if module and m.split(".")[0] in {NOT_ON_THE_LEARNER_PATH!r})
assert not loaded, loaded
"""
    result = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr


def test_the_recorder_and_the_bridge_start_without_torch():
    """Every launch, respawn and kill-matrix round starts them: torch's import is ~1.3 s of CPU each."""
    script = ("import sys, sugarl_ros.nodes.recorder, sim_bridge.node, sim_bridge.backends.robosuite, "
              "sim_bridge.backends.atari; print(sorted(m for m in sys.modules if m.split('.')[0] == 'torch')[:3])")
    result = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0 and result.stdout.strip() == "[]", result.stdout + result.stderr


def test_the_readme_layout_names_every_entry_point_launch_config_and_bench():
    import re

    readme = (ROOT / "README.md").read_text()
    block = re.search(r"## Layout\n.*?```\n(.*?)```", readme, re.S).group(1)
    setup = (ROOT / "setup.py").read_text()
    scripts = re.findall(r'"([\w-]+) = [\w.]+:main"', setup)
    assert len(scripts) >= 13, scripts
    named = set(re.findall(r"[\w.-]+", block))
    missing = [s for s in scripts if s not in named]
    missing += [p.name for p in sorted((ROOT / "configs").glob("*.yaml")) if p.name not in named]
    missing += [p.name for p in sorted((ROOT / "bench").iterdir()) if p.suffix in (".py", ".sh") and p.name not in named]
    assert not missing, f"README's layout does not name {missing}"
