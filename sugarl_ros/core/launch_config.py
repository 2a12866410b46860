"""Launch configs (pure: YAML, no ROS): what `sugarl-launch` starts, parsed and checked before anything runs.

A launch config is a YAML mapping (`LaunchConfig`): the run's name and folder, the number of actor
groups, the seed, the nodes (`NodeSpec`: executable or module, role, respawn and required settings,
container, parameters with {group}, {seed}, {run_dir} and {shared.NAME} substituted) and `shared`
parameters, given to every node that declares them: a value the bridge, the policies and the trainer
must agree on (the game, the view, the task) is written once, and `--set shared.atari_game=breakout`
changes it for all. A `profile` (the shared backend's named settings, e.g. atari's `paper`) fills the
shared block under the values it sets itself.
`load(path, overrides)` reads one with `--set key=value` overrides applied (`apply_override`); a bad
file or key raises ConfigError naming both.
"""
from __future__ import annotations

import copy
import dataclasses
import functools
import json
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

BAD_CONFIG = 2
EXECUTABLES = {   # node executable -> the module its process runs
    "sim_bridge": "sim_bridge.node",
    "pvm_node": "sugarl_ros.nodes.pvm_node",
    "policy_node": "sugarl_ros.nodes.policy_node",
    "recorder": "sugarl_ros.nodes.recorder",
    "trainer": "sugarl_ros.nodes.trainer",
    "camera_adapter": "sugarl_ros.nodes.camera_adapter",
    "command_output": "sugarl_ros.nodes.command_output",
}
ROLES = ("actor", "learner")


class ConfigError(ValueError):
    """A launch config that cannot be started; the message names the file and the key."""


@dataclass
class NodeSpec:
    """One node of a launch config."""

    name: str                          # node name (and the default executable)
    executable: str = ""               # sim_bridge | pvm_node | policy_node | recorder | trainer ('' : the name)
    module: str = ""                   # a Python module to run instead (your own node); executable is then free
    role: str = "actor"                # actor: one per group under its namespace | learner: one, at the root
    required: bool = False             # its exit ends the launch (with respawn: its clean exit; a crash restarts it)
    respawn: bool = False              # restart it when it exits
    respawn_delay: float = 1.0         # seconds before a restart
    respawn_max_retries: int = -1      # restarts allowed (-1: unlimited)
    sim_time: bool = True              # use_sim_time (actor nodes other than the bridge: its /clock)
    container: str = ""                # nodes naming one container share a process ('' : a process of its own)
    enabled: bool = True               # false: the run leaves it out (e.g. "{shared.record}": a switch set once)
    parameters: dict = field(default_factory=dict)   # ROS parameters; {group}, {seed}, {run_dir}, {shared.NAME} substituted


@dataclass
class LaunchConfig:
    """A launch config file (YAML)."""

    name: str = "run"                  # the run: runs_dir/name/ holds the resolved config, params, logs, bags
    runs_dir: str = "runs"             # where run directories go (relative to the working directory)
    actors: int = 1                    # actor groups actor_0 .. actor_{N-1}
    seed: int = 0                      # group k's {seed} is seed + k
    nodes: list = field(default_factory=list)   # NodeSpec mappings, started in this order
    shared: dict = field(default_factory=dict)  # parameters every node that declares them gets (set once: no node sets them too)
    profile: str = ""                  # the shared backend's named settings (atari: ours | paper), under the shared values


def _check_keys(where: str, mapping: dict, cls: type) -> None:
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(k for k in set(mapping) - known if not str(k).startswith("x-"))   # x-: anchors only
    if unknown:
        raise ConfigError(f"{where}: unknown keys {unknown} (known: {sorted(known)})")


def _typed(where: str, value: Any, kind: type) -> Any:
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise ConfigError(f"{where} must be {kind.__name__}, got {value!r}")
    return value


def parse_config(raw: Any, source: str) -> LaunchConfig:
    """LaunchConfig of a loaded YAML mapping; ConfigError names the file and the key."""
    if not isinstance(raw, dict):
        raise ConfigError(f"{source}: a launch config is a YAML mapping, got {type(raw).__name__}")
    _check_keys(source, raw, LaunchConfig)
    defaults = LaunchConfig()
    cfg = LaunchConfig(**{f.name: copy.deepcopy(raw.get(f.name, getattr(defaults, f.name))) for f in dataclasses.fields(LaunchConfig)})
    cfg.name = _typed(f"{source}: name", cfg.name, str)
    cfg.runs_dir = _typed(f"{source}: runs_dir", cfg.runs_dir, str)
    cfg.actors = _typed(f"{source}: actors", cfg.actors, int)
    cfg.seed = _typed(f"{source}: seed", cfg.seed, int)
    if cfg.actors < 0 or not cfg.name or "/" in cfg.name:
        raise ConfigError(f"{source}: actors must be >= 0 and name a plain non-empty name, got {cfg.actors}, {cfg.name!r}")
    if not isinstance(cfg.nodes, list) or not cfg.nodes:
        raise ConfigError(f"{source}: nodes must be a non-empty list of node mappings")
    specs, names = [], set()
    for i, node in enumerate(cfg.nodes):
        where = f"{source}: nodes[{i}]"
        if not isinstance(node, dict) or "name" not in node:
            raise ConfigError(f"{where} must be a mapping with a name")
        _check_keys(where, node, NodeSpec)
        spec = NodeSpec(**node)
        where = f"{source}: node {spec.name}"
        spec.executable = spec.executable or spec.name
        for key, kind in (("name", str), ("executable", str), ("module", str), ("role", str), ("required", bool),
                          ("respawn", bool), ("respawn_delay", float), ("respawn_max_retries", int), ("sim_time", bool),
                          ("container", str), ("parameters", dict)):
            value = getattr(spec, key)   # null: the default
            setattr(spec, key, _typed(f"{where}: {key}", getattr(NodeSpec(name=""), key) if value is None else value, kind))
        if not spec.name:
            raise ConfigError(f"{source}: nodes[{i}] needs a non-empty name")
        if spec.executable not in EXECUTABLES and not spec.module:
            raise ConfigError(f"{where}: executable {spec.executable!r} is not one of {sorted(EXECUTABLES)}")
        if spec.role not in ROLES:
            raise ConfigError(f"{where}: role must be one of {ROLES}, got {spec.role!r}")
        if spec.name in names:
            raise ConfigError(f"{where}: two nodes have this name")
        if spec.respawn_delay < 0 or spec.respawn_max_retries < -1:
            raise ConfigError(f"{where}: respawn_delay must be >= 0 and respawn_max_retries >= -1")
        names.add(spec.name)
        specs.append(spec)
    for container in {s.container for s in specs if s.container}:
        members = [s for s in specs if s.container == container]
        if container in names or "/" in container:
            raise ConfigError(f"{source}: container {container!r} must be a plain name that no node has")
        if len({s.role for s in members}) > 1:
            raise ConfigError(f"{source}: container {container!r} mixes roles ({', '.join(f'{s.name}: {s.role}' for s in members)}); "
                              "one process runs in one place")
    cfg.nodes = specs
    cfg.shared = _typed(f"{source}: shared", {} if cfg.shared is None else cfg.shared, dict)
    cfg.profile = _typed(f"{source}: profile", cfg.profile or "", str)
    if cfg.profile:   # its values go to the shared block; a value the config shares itself wins (one switch changed)
        from sugarl_ros.core import backends

        if "backend" not in cfg.shared:
            raise ConfigError(f"{source}: profile {cfg.profile} needs shared.backend (the backend whose profile it is)")
        try:
            chosen = backends.backend(cfg.shared["backend"]).profile_parameters(cfg.profile)
        except ValueError as exc:
            raise ConfigError(f"{source}: profile: {exc}") from None
        cfg.shared = {**chosen, **cfg.shared}
    _check_shared(cfg, source)
    for spec in cfg.nodes:   # {shared.NAME} names a shared value, or the node would get the braces
        unknown = sorted(shared_placeholders(spec) - set(cfg.shared))
        if unknown:
            raise ConfigError(f"{source}: node {spec.name}: {', '.join('{shared.' + k + '}' for k in unknown)} "
                              "names no shared value (nor does the profile give it)")
        enabled = _substitute(spec.enabled, {f"shared.{k}": v for k, v in cfg.shared.items()})
        spec.enabled = _typed(f"{source}: node {spec.name}: enabled", True if enabled is None else enabled, bool)
    cfg.nodes = [spec for spec in cfg.nodes if spec.enabled]
    if not cfg.nodes:
        raise ConfigError(f"{source}: every node is disabled (enabled: false)")
    return cfg


# the config class whose fields are each executable's parameters (what `shared` values go to)
CONFIG_DIRS = (Path(__file__).resolve().parents[2] / "config",   # the source tree's (an editable install)
               Path(sys.prefix) / "share" / "sugarl_ros" / "config")  # an installed package's data files


def node_parameters(spec: NodeSpec) -> set[str]:
    """The parameter names a node declares: the keys of its executable's generated parameters file
    (config/NODE.yaml, which a test keeps equal to its config's fields), read without importing the node;
    a `module:` node's are unknown: none."""
    if spec.module or spec.executable not in EXECUTABLES:
        return set()
    return set(_declared(spec.executable))


@functools.lru_cache(maxsize=None)
def _declared(executable: str) -> tuple[str, ...]:
    for folder in CONFIG_DIRS:
        path = folder / f"{executable}.yaml"
        if path.exists():
            return tuple(yaml.safe_load(path.read_text())["/**"]["ros__parameters"])
    raise ConfigError(f"no generated parameters file {executable}.yaml in {' or '.join(map(str, CONFIG_DIRS))}: "
                      "reinstall the package (its config/ files are data files)")


def shared_for(cfg: LaunchConfig, spec: NodeSpec) -> dict:
    """The `shared` parameters node `spec` declares, with their values."""
    declared = node_parameters(spec)
    return {k: v for k, v in cfg.shared.items() if k in declared}


def parameters_of(cfg: LaunchConfig, name: str) -> dict | None:
    """The parameters node `name` is given (its own, {shared.NAME} substituted, and the shared ones it
    declares); None: no such node."""
    spec = next((s for s in cfg.nodes if s.name == name), None)
    own = None if spec is None else _substitute(spec.parameters, {f"shared.{k}": v for k, v in cfg.shared.items()})
    return None if spec is None else {**shared_for(cfg, spec), **own}


def shared_placeholders(spec: NodeSpec) -> set[str]:
    """The shared values a node names as {shared.NAME} (in its parameters or its enabled switch)."""
    return set(re.findall(r"\{shared\.(\w+)\}", str((spec.parameters, spec.enabled))))


def _check_shared(cfg: LaunchConfig, source: str) -> None:
    """ConfigError for a shared parameter no node declares (a misspelt name). A node that sets a shared
    parameter itself keeps its own value (`parameters_of`)."""
    if not cfg.shared:
        return
    declared = set().union(*(node_parameters(spec) for spec in cfg.nodes))
    placed = set().union(*(shared_placeholders(spec) for spec in cfg.nodes))
    unused = sorted(set(cfg.shared) - declared - placed)
    if unused:
        raise ConfigError(f"{source}: shared parameters {unused} are declared by no node of the config")


def apply_override(raw: dict, assignment: str) -> None:
    """Apply `key=value` to a loaded config: dotted keys, list items of `nodes` by their name; a plain NAME that
    is not a key of the config itself but one of its shared values means shared.NAME (`--set checkpoint=...`)."""
    if "=" not in assignment:
        raise ConfigError(f"--set {assignment!r}: expected key=value")
    key, text = assignment.split("=", 1)
    known = {f.name for f in dataclasses.fields(LaunchConfig)}
    if "." not in key and key not in known:
        if not isinstance(raw.get("shared"), dict) or key not in raw["shared"]:
            raise ConfigError(f"--set {key}: neither a key of the launch config ({sorted(known)}) nor one of its shared "
                              f"values ({sorted(raw.get('shared') or {})})")
        key = f"shared.{key}"
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"--set {key}: value {text!r} is not YAML: {exc}") from exc
    parts, target = key.split("."), raw
    for i, part in enumerate(parts[:-1]):
        if isinstance(target, list):
            match = [n for n in target if isinstance(n, dict) and n.get("name") == part]
            if not match:
                raise ConfigError(f"--set {key}: no node named {part!r}")
            target = match[0]
        else:
            if part not in target:
                target[part] = {}
            target = target[part]
        if not isinstance(target, (dict, list)):
            raise ConfigError(f"--set {key}: {'.'.join(parts[:i + 1])} is not a mapping")
    if not isinstance(target, dict):
        raise ConfigError(f"--set {key}: the last part must name a key of a mapping")
    target[parts[-1]] = value


def _substitute(value: Any, values: dict[str, Any]) -> Any:
    if isinstance(value, str):
        for key, sub in values.items():
            if value == "{" + key + "}":
                return sub        # a whole-value placeholder keeps its type (e.g. an int seed)
            value = value.replace("{" + key + "}", str(sub))
        return value
    if isinstance(value, list):
        return [_substitute(v, values) for v in value]
    if isinstance(value, dict):
        return {k: _substitute(v, values) for k, v in value.items()}
    return value


def container_spec(name: str, members: list[NodeSpec]) -> NodeSpec:
    """The process settings of a container: required if one member is, respawning only if all are (the
    longest delay, the fewest retries)."""
    retries = [m.respawn_max_retries for m in members if m.respawn_max_retries >= 0]
    return NodeSpec(name=name, executable="container", role=members[0].role, required=any(m.required for m in members),
                    respawn=all(m.respawn for m in members), respawn_delay=max(m.respawn_delay for m in members),
                    respawn_max_retries=min(retries) if retries else -1, container=name)


def load(path: str, overrides: list[str]) -> tuple[dict, LaunchConfig]:
    try:
        raw = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"cannot read launch config {path}: {exc}") from exc
    if isinstance(raw, dict):   # anything else is refused by parse_config, naming the file
        for assignment in overrides:
            apply_override(raw, assignment)
    return raw, parse_config(raw, path)


def max_updates_of(config: Path, overrides: dict) -> int | None:
    """The trainer's max_updates in a config after its --set overrides (`load`, as sugarl-launch
    reads it), for the progress bar; None without a trainer or a limit."""
    limit = (parameters_of(load(str(config), [f"{k}={v}" for k, v in overrides.items()])[1], "trainer") or {}).get("max_updates")
    return int(limit or 0) or None


def experiment_record(config: Path, overrides: dict, seeds: list[int], episodes: int, horizon: int, look_away_deg: float) -> dict:
    """What an experiment is (its <out>/config.json): the launch config as its --set overrides resolve it
    (without runs_dir, name and seed, which the experiment sets for each seed), its seeds and its
    evaluation. ConfigError (a ValueError) names a config that cannot be read."""
    raw, _ = load(str(config), [f"{k}={v}" for k, v in overrides.items()])
    launch = {k: v for k, v in raw.items() if k not in ("runs_dir", "name", "seed")}
    return json.loads(json.dumps({"launch": launch, "seeds": list(seeds),
                                  "eval": {"episodes": episodes, "horizon": horizon, "look_away_deg": look_away_deg}}))
