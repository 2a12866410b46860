"""One registry for simulator backends, one for agent families (DESIGN.md "Registries, not branches"):

- over the import graph and the syntax trees: no project module outside the registries and their
  modules imports a backend or family module, compares a backend or family name, tests an agent or
  an env by isinstance, or keeps a flag named after one;
- a third backend and a third family, defined here only, run through BridgeCore, the recorder, the
  trainer and the policy: one module and one registry entry each is enough.
"""
from __future__ import annotations

import ast
import dataclasses
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch
from rclpy.serialization import serialize_message

from factories import policy_config, trainer_config
from sim_bridge.backends.base import Backend
from sim_bridge.bridge import BridgeCore
from sugarl_ros.core import agents, backends, checkpoints
from sugarl_ros.core.agents.base import AgentFamily
from sugarl_ros.core.backends.spec import BackendSpec
from sugarl_ros.core.bags import TOPICS
from sugarl_ros.core.checks import InputRejected
from sugarl_ros.core.policy import PolicyCore
from sugarl_ros.core.pvm import PVMBuffer
from sugarl_ros.core.recording import EpisodeRecorder
from sugarl_ros.core.replay import ReplayBuffer
from sugarl_ros.core.spaces import Box, Spaces
from sugarl_ros.core.trainer import TrainerCore
from sugarl_ros.ros import ros_io
from test_layers import modules

# the packages of the registries and of what they register: their modules may name a backend or a family
REGISTRY_PACKAGES = ("sugarl_ros.core.backends", "sim_bridge.backends", "sugarl_ros.core.agents")
INTERFACES = {"sugarl_ros.core.backends", "sugarl_ros.core.backends.spec", "sim_bridge.backends", "sim_bridge.backends.base",
              "sugarl_ros.core.agents", "sugarl_ros.core.agents.base"}
ENVS = ("sim_bridge.env", "sim_bridge.atari_env", "sim_bridge.dmc_env", "sim_bridge.render")   # the simulators a backend's runtime wraps
NAMES = set(backends.BACKENDS) | set(agents.FAMILIES)


def inside(module: str) -> bool:
    return module in ENVS or any(module == p or module.startswith(p + ".") for p in REGISTRY_PACKAGES)


def registered_modules() -> set[str]:
    """The modules of backends and families (what only the registries' packages may import)."""
    return {m for m in modules() if inside(m) and m not in INTERFACES}


def imported(tree: ast.AST) -> set[str]:
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            out |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
    return out


def classes_of(names: set[str]) -> set[str]:
    found = modules()
    return {node.name for m in names for node in ast.walk(ast.parse(found[m].read_text())) if isinstance(node, ast.ClassDef)}


def branches(tree: ast.AST, classes: set[str]) -> list[str]:
    """Every comparison with a backend or family name, isinstance test against a backend's or a family's
    class, and assignment of a name derived flag (`self.atari = ...`), with its line."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Compare):
            values = [node.left, *node.comparators]
            literals = [c.value for v in values for c in ast.walk(v) if isinstance(c, ast.Constant) and isinstance(c.value, str)]
            if NAMES & set(literals):
                found.append(f"line {node.lineno}: compares with {sorted(NAMES & set(literals))}")
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "isinstance":
            names = {n.id if isinstance(n, ast.Name) else n.attr for n in ast.walk(node.args[1])
                     if isinstance(n, (ast.Name, ast.Attribute))}
            if names & classes:
                found.append(f"line {node.lineno}: isinstance against {sorted(names & classes)}")
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for target in targets:
                name = target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", "")
                if name in NAMES:
                    found.append(f"line {node.lineno}: a flag named {name!r}")
    return found


def test_outside_the_registries_no_module_imports_compares_or_tests_a_backend_or_a_family():
    registered = registered_modules()
    assert {"sugarl_ros.core.agents.drq", "sugarl_ros.core.agents.dqn", "sim_bridge.backends.atari",
            "sugarl_ros.core.backends.robosuite", "sim_bridge.atari_env"} <= registered
    classes = classes_of(registered)
    assert {"SugarlAgent", "SugarlDqnAgent", "ActiveCameraEnv", "AtariBackend"} <= classes
    wrong = []
    for name, path in modules().items():
        if inside(name):
            continue
        tree = ast.parse(path.read_text(), str(path))
        wrong += [f"{name} imports {m}" for m in sorted(imported(tree) & registered)]
        wrong += [f"{name} {b}" for b in branches(tree, classes)]
    assert not wrong, "\n".join(wrong)


def test_the_checker_finds_each_kind_of_branch():
    """What the test above looks for, each written once the way the stack used to branch."""
    classes = {"SugarlDqnAgent", "AtariCameraEnv"}
    source = '''
if config.backend == "atari":
    pass
ok = family in ("dqn", "x")
self.atari = isinstance(env, AtariCameraEnv)
if isinstance(agent, mod.SugarlDqnAgent):
    pass
'''
    found = branches(ast.parse(source), classes)
    assert sorted(int(re.match(r"line (\d+)", f).group(1)) for f in found) == [2, 4, 5, 5, 6], found
    assert not branches(ast.parse('spec = backends.backend("atari")\nif kind == "twist":\n    pass'), classes)
    assert imported(ast.parse("from sim_bridge.backends import atari_runs")) >= {"sim_bridge.backends.atari_runs"}


# --- a third backend and a third family, nowhere but here ----------------------------------------------
@dataclass(frozen=True)
class LineSettings:
    """A dot on a line the motor action pushes, seen by a 1-D camera window the sensory action slides."""

    size: int = 12          # image side
    horizon: int = 6        # agent steps per episode


class LineSpec(BackendSpec):
    name, settings_type, eval_views = "line", LineSettings, ("learned",)

    def spaces(self, settings: LineSettings) -> Spaces:
        return Spaces(self.name, Box(2), Box(1), 1, settings.size, "line")

    def step_duration(self, settings: LineSettings) -> float:
        return 0.1

    def sensory_command(self, sensory: np.ndarray, settings: LineSettings, step_s: float | None = None):
        return "camera/cmd_vel", ((0.0, float(sensory[0]), 0.0), (0.0, 0.0, 0.0))


class LineBackend(Backend):
    spec, step_duration, motor_dim, pose_frame = LineSpec(), 0.1, 2, "line"

    def __init__(self, settings: LineSettings) -> None:
        self.settings, self.dot, self.window, self.t = settings, 0.5, 0.0, 0

    @classmethod
    def make(cls, settings: LineSettings, seed: int = 0) -> "LineBackend":
        return cls(settings)

    def motor_command(self, action: np.ndarray):
        return np.clip(action, -1, 1), bool(np.any(np.abs(action) > 1))

    def sensory_command(self, topic: str, payload) -> np.ndarray:
        linear, angular = self.twist_values(payload)
        if any(angular) or linear[0] or linear[2]:
            raise InputRejected("cmd_vel_not_a_slide", "the line's camera slides along linear.y only")
        return np.array([np.clip(linear[1], -1, 1)])

    def zero_sensory(self) -> np.ndarray:
        return np.zeros(1)

    def _observe(self) -> dict:
        size = self.settings.size
        image = np.zeros((size, size, 1), np.uint8)
        column = int(np.clip((self.dot - self.window) * size, 0, size - 1))
        image[:, column] = 255
        return {"rgb": image, "depth": None, "pose": np.eye(4)}

    def reset(self, seed: int | None = None):
        self.dot, self.window, self.t = 0.5, 0.0, 0
        return self._observe(), {"motor_action": np.zeros(0, np.float32), "sensory_action": np.zeros(1, np.float32),
                                 "camera_delta": np.zeros(1), "success": False}

    def step(self, motor: np.ndarray, sensory: np.ndarray):
        self.dot = float(np.clip(self.dot + 0.1 * motor[0], 0, 1))
        self.window = float(np.clip(self.window + 0.05 * sensory[0], -0.5, 0.5))
        self.t += 1
        info = {"motor_action": motor.astype(np.float32), "sensory_action": sensory.astype(np.float32),
                "camera_delta": sensory.copy(), "success": False}
        return self._observe(), -abs(self.dot - 0.8), False, self.t >= self.settings.horizon, info


@dataclass(frozen=True)
class MeanConfig:
    """A family that regresses the motor action on the image's mean (a real, tiny learner)."""

    lr: float = 0.1             # learning rate
    batch_size: int = 4         # transitions per update
    pvm_mode: str = "stack"     # what the pvm node fuses for it
    frame_stack: int = 1        # frames it sees
    sensory_policy: str = "learned"   # its camera is its own


class MeanAgent:
    family_name = "mean"

    def __init__(self, spaces: Spaces, cfg: MeanConfig, seed: int) -> None:
        self.spaces, self.cfg, self.backend, self.intrinsics = spaces, cfg, spaces.backend, None
        self.weights = torch.zeros(spaces.motor.size + spaces.sensory.size)
        self.rng, self.step, self.updates = np.random.default_rng(seed), 0, 0

    def act(self, obs: np.ndarray, explore: bool = True, episode_step: int = 0):
        x = float(np.asarray(obs, np.float32).mean() / 255)
        action = np.tanh(self.weights.numpy() * x) + (self.rng.normal(0, 0.3, len(self.weights)) if explore else 0)
        self.step += int(explore)
        m = self.spaces.motor.size
        return np.clip(action[:m], -1, 1), np.clip(action[m:], -1, 1)

    def updates_due(self) -> int:
        return max(0, self.step // 2 - self.updates)

    def update(self, batch) -> dict:
        x = torch.as_tensor(batch.gather_frames(batch.obs_slots)).float().mean(dim=(1, 2, 3, 4)) / 255
        target = torch.as_tensor(np.concatenate([batch.motor, batch.sensory], axis=1))
        loss = ((torch.tanh(self.weights[None] * x[:, None]) - target) ** 2).mean()
        self.weights -= self.cfg.lr * torch.autograd.functional.jacobian(
            lambda w: ((torch.tanh(w[None] * x[:, None]) - target) ** 2).mean(), self.weights)
        self.updates += 1
        return {"loss": float(loss)}

    def save(self, path, replay=None) -> None:
        checkpoints.write({"format": MeanFamily.formats[0], "weights": self.weights, "step": self.step,
                           "updates": self.updates, "backend": self.backend, "size": self.spaces.size}, path)

    save_acting = save


class MeanFamily(AgentFamily):
    name, title, config_type, default_backend = "mean", "mean regression", MeanConfig, "line"
    formats = ("test_registries.mean/1",)
    update_fields = ("update", "agent_step", "loss")
    plot_panels = (({"loss": "loss"}, "loss"),)

    def check(self, cfg, spaces: Spaces) -> None:
        if not isinstance(spaces.motor, Box):
            raise ValueError("the mean family needs continuous actions")

    def build(self, cfg, spaces, device, seed, intrinsics=None):
        return MeanAgent(spaces, cfg, seed)

    def replay(self, agent, seed):
        size = agent.spaces.size
        return ReplayBuffer(200, (size, size), agent.spaces.motor.size, agent.spaces.sensory.size, frame_stack=1, n_step=1,
                            seed=seed, batch_size=agent.cfg.batch_size, channels=agent.spaces.channels)

    def load(self, path, device=None, replay=None):
        state = checkpoints.read(path, self.formats[0])
        agent = self.build(MeanConfig(), LineSpec().spaces(LineSettings(size=state["size"])), device, 0)
        agent.weights, agent.step, agent.updates = state["weights"], state["step"], state["updates"]
        return agent

    def load_acting(self, agent, path) -> int:
        loaded = self.load(path)
        agent.weights = loaded.weights
        return loaded.step

    def spaces_of(self, agent) -> Spaces:
        return agent.spaces

    def first_update(self, cfg) -> int:
        return 2


@pytest.fixture
def third(monkeypatch):
    monkeypatch.setitem(backends.BACKENDS, "line", LineSpec)
    monkeypatch.setattr(LineSpec, "runtime", LineBackend)
    monkeypatch.setitem(agents.FAMILIES, "mean", MeanFamily())


def test_a_backend_and_a_family_defined_here_run_through_the_bridge_the_recorder_the_trainer_and_the_policy(third, tmp_path):
    backend = backends.runtime("line").make(LineSettings(), seed=0)
    bridge = BridgeCore(backend)
    observation = bridge.reset(seed=0)
    names = {t: f"/actor_0/{t}" for t in TOPICS}
    recorder = EpisodeRecorder(tmp_path / "bags" / "actor_0", names, episodes_per_bag=1, max_episodes=3,
                               topics=("camera/image_raw", "camera/pose", "sim/step_info"))
    rng = np.random.default_rng(0)

    def record(obs) -> None:
        info = ros_io.step_info(obs, bridge.counters)
        recorder.on_message("camera/image_raw", serialize_message(ros_io.frame_to_image(obs.rgb, obs.stamp_ns)), 0.0)
        recorder.on_message("camera/pose", serialize_message(ros_io.pose_stamped(obs.world_from_optical, obs.stamp_ns)), 0.0)
        recorder.on_message("sim/step_info", serialize_message(info), 0.0, (info.episode_id, info.step,
                                                                             info.terminated or info.truncated))
    record(observation)
    while not recorder.done:
        bridge.on_twist((0.0, float(rng.uniform(-1, 1)), 0.0), (0.0, 0.0, 0.0), now=0.0)
        with pytest.raises(InputRejected, match="linear.y only"):   # the backend's own rule, counted by the bridge
            bridge.on_twist((0.0, 0.0, 0.0), (0.0, 0.0, 0.3), now=0.0)
        for obs in bridge.on_motor(rng.uniform(-1.5, 1.5, 2), bridge.last.stamp_ns, now=0.0):
            record(obs)
    recorder.close()
    assert bridge.counters.rejected_cmd_vel == bridge.steps_taken and bridge.counters.clipped_motor_commands > 0

    cfg = trainer_config(agent_family="mean", bag_dirs=(str(tmp_path / "bags" / "*"),), checkpoint_dir=str(tmp_path / "ckpt"),
                         max_updates=5)
    assert cfg.backend_name == "line" and cfg.spaces.task == "line"
    trainer = TrainerCore(cfg)
    assert trainer.scan() == 3 * LineSettings.horizon and not any(trainer.seen.values()), trainer.seen
    trainer.train(budget_s=30)
    assert trainer.agent.updates == 5 and trainer.save() is not None
    assert (tmp_path / "ckpt" / "metrics" / "updates.csv").read_text().splitlines()[0] == "update,agent_step,loss"
    trainer.close()
    from sugarl_ros.core.plots import learning_curves   # the family's panels, and none at all

    for panels in (MeanFamily.plot_panels, ()):
        out = learning_curves(tmp_path / "ckpt" / "metrics", panels, tmp_path / f"curves{len(panels)}.png")
        assert out is not None and out.stat().st_size > 1000

    policy = PolicyCore(policy_config(agent_family="mean", checkpoint=str(tmp_path / "ckpt" / "acting.pt")))
    pvm = PVMBuffer(1, "stack")
    pvm.add(0, observation.rgb, None, observation.world_from_optical)
    motor, sensory, log = policy.act(1, pvm.observation(), 0)
    assert any("loaded checkpoint" in line for line in log) and motor.shape == (2,) and sensory.shape == (1,)
    assert torch.equal(policy.agent.weights, trainer.agent.weights)
    topic, payload = policy.cfg.sensory_command(sensory)
    assert bridge.on_sensory(topic, payload, now=0.0)[0] == pytest.approx(sensory[0])   # the wire, both ways
    with pytest.raises(ValueError, match="the mean family needs continuous actions"):
        policy_config(agent_family="mean", backend="atari")
    assert dataclasses.replace(cfg, backend="").backend_name == "line"


OLD = Path(__file__).resolve().parent / "data" / "old_checkpoints"   # written by c5c198b (test/data/README.md)


@pytest.mark.parametrize("name", ["drq", "dqn"])
def test_checkpoints_written_before_the_registries_load_through_them_and_act_as_they_did(name):
    """Tiny full and acting checkpoints of both families saved by the code before this layout (old format
    ids, no sensory size or backend): the registry finds their family, they load, and they choose the
    actions that code chose on the same observation."""
    import json

    expected = json.loads((OLD / "c5c198b_actions.json").read_text())[name]
    obs = np.random.default_rng(expected["obs_seed"]).integers(0, 256 if name == "dqn" else 255, expected["obs_shape"],
                                                              dtype=np.uint8)
    full, acting = OLD / f"{name}_c5c198b.pt", OLD / f"{name}_acting_c5c198b.pt"
    family = agents.family_of_checkpoint(full)
    assert family.name == name and agents.family_of_checkpoint(acting).name == name
    agent = family.load(full, "cpu")
    assert agent.step == expected["step"]
    if name == "dqn":   # its inverse models were trained on the frame pair, before the difference was the default
        assert agent.cfg.inverse_frames == "pair" and not agent.inverse[0].difference
    motor, sensory = family.act(agent, obs, False, 0)
    want = (expected["motor"], expected["sensory"]) if name == "drq" else ([expected["action"][0]], [expected["action"][1]])
    np.testing.assert_allclose(motor, want[0], rtol=0, atol=1e-6)
    np.testing.assert_allclose(sensory, want[1], rtol=0, atol=1e-6)
    fresh = family.build(agent.cfg, family.spaces_of(agent), "cpu", seed=99)
    assert family.load_acting(fresh, acting) == expected["step"]
    np.testing.assert_allclose(np.concatenate(family.act(fresh, obs, False, 0)), np.concatenate(want), rtol=0, atol=1e-6)
    with pytest.raises(checkpoints.CheckpointError, match="acting weights only"):
        family.load(acting, "cpu")


def test_a_backend_with_fewer_sensory_values_than_step_infos_slots_gets_them_zero_padded_in_the_message():
    """StepInfo's sensory_action and camera_delta have 5 slots; a backend with fewer (the line's 1, DeepMind
    Control's 2) is zero-padded, not serialised past its array's end (rclpy takes the short array), and one
    with more is refused by name."""
    from types import SimpleNamespace

    from rclpy.serialization import deserialize_message
    from sugarl_msgs.msg import StepInfo

    counters = SimpleNamespace(rejected_motor_commands=0, clipped_motor_commands=0, rejected_cmd_vel=0)
    obs = SimpleNamespace(episode_id=1, step=2, reward=0.5, terminated=False, truncated=False, success=False,
                          motor_action=np.array([0.1, 0.2]), sensory_action=np.array([-0.75]),
                          camera_delta=np.array([0.01, 0.02]), stamp_ns=3)
    for _ in range(20):   # the bytes past a short array are whatever the allocator left there
        back = deserialize_message(serialize_message(ros_io.step_info(obs, counters)), StepInfo)
        assert list(back.sensory_action) == [-0.75, 0, 0, 0, 0] and list(back.camera_delta) == [0.01, 0.02, 0, 0, 0]
    with pytest.raises(ValueError, match="sensory_action has 5 slots, the backend gave 6"):
        ros_io.step_info(SimpleNamespace(**{**vars(obs), "sensory_action": np.zeros(6)}), counters)
