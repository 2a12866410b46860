"""Configuration dataclasses as flat parameter tables: the one source of ROS parameters, YAML files and
README lists.

A config is a frozen dataclass whose fields each carry a one-line comment (the description). Nested
dataclass fields are flattened with a prefix (the field name and "_", or `metadata["prefix"]`); a
field may give its flat name in `metadata["param"]`.
"""
from __future__ import annotations

import dataclasses
import inspect
import re
from dataclasses import dataclass
from typing import Any

import yaml


@dataclass(frozen=True)
class Param:
    name: str                  # flat name, e.g. camera_workspace_min
    path: tuple[str, ...]      # attribute path in the config, e.g. ("env", "camera", "workspace_min")
    default: Any               # as YAML and ROS take it (tuples as lists)
    description: str


def field_comments(cls: type) -> dict[str, str]:
    """The comment written beside each field of a config dataclass (its one description)."""
    comments = {}
    for line in inspect.getsource(cls).splitlines():
        match = re.match(r"\s+(\w+): [^=]+=.*?#\s*(.*)$", line)
        if match:
            comments[match.group(1)] = match.group(2).strip()
    return comments


def _plain(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


def parameters(cls: type, prefix: str = "", path: tuple[str, ...] = ()) -> list[Param]:
    """The flat parameters of a config dataclass, in field order; ValueError when two fields flatten to one name."""
    table = _parameters(cls, prefix, path)
    seen: dict[str, tuple[str, ...]] = {}
    for p in table:
        if p.name in seen:
            raise ValueError(f"{cls.__name__}: fields {'.'.join(seen[p.name])} and {'.'.join(p.path)} are both parameter {p.name}")
        seen[p.name] = p.path
    return table


def _parameters(cls: type, prefix: str = "", path: tuple[str, ...] = ()) -> list[Param]:
    comments, defaults, out = field_comments(cls), cls(), []
    for f in dataclasses.fields(cls):
        default = getattr(defaults, f.name)
        if dataclasses.is_dataclass(default):
            out += _parameters(type(default), prefix + f.metadata.get("prefix", f"{f.name}_"), path + (f.name,))
        else:
            out.append(Param(prefix + f.metadata.get("param", f.name), path + (f.name,), _plain(default),
                             comments.get(f.name, "")))
    return out


def values(config: Any, cls: type | None = None) -> dict[str, Any]:
    """The flat parameter values of a config instance, by parameter name (`from_parameters`'s inverse)."""
    out = {}
    for p in parameters(cls or type(config)):
        value = config
        for name in p.path:
            value = getattr(value, name)
        out[p.name] = _plain(value)
    return out


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _coerce(name: str, value: Any, default: Any) -> Any:
    """A parameter value in the type of the field's default (ints for floats, lists for tuples);
    ValueError names the parameter whose value has the wrong type."""
    if default is None:
        return value
    if isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif isinstance(default, float):
        ok = _number(value)
        value = float(value) if ok else value
    elif isinstance(default, tuple) and default and all(isinstance(v, str) for v in default):
        ok = isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value)
        value = tuple(value) if ok else value
    elif isinstance(default, tuple):
        ok = isinstance(value, (list, tuple)) and all(_number(v) for v in value)
        value = tuple(float(v) for v in value) if ok else value
    else:
        ok = isinstance(value, type(default))
    if not ok:
        raise ValueError(f"parameter {name} must be of type {type(default).__name__} like its default {_plain(default)!r}, "
                         f"got {value!r}")
    return value


def from_parameters(cls: type, values: dict[str, Any]) -> Any:
    """The config of flat parameter values (missing ones keep their defaults); unknown names are refused.
    Bad values raise the dataclass's own ValueError, which names the field."""
    table = parameters(cls)
    unknown = sorted(set(values) - {p.name for p in table})
    if unknown:
        raise ValueError(f"unknown parameters {unknown}; known: {[p.name for p in table]}")
    return _build(cls, {p.path: (p.name, values[p.name]) for p in table if p.name in values}, ())


def _build(cls: type, by_path: dict[tuple[str, ...], Any], path: tuple[str, ...]) -> Any:
    defaults, kwargs = cls(), {}
    for f in dataclasses.fields(cls):
        default = getattr(defaults, f.name)
        if dataclasses.is_dataclass(default):
            kwargs[f.name] = _build(type(default), by_path, path + (f.name,))
        elif path + (f.name,) in by_path:
            kwargs[f.name] = _coerce(*by_path[path + (f.name,)], default)
    return cls(**kwargs)


def _yaml_value(value: Any) -> str:
    return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix("...").strip()


def _lines(cls: type, indent: str) -> list[str]:
    return [(f"{indent}{p.name}: {_yaml_value(p.default)}".ljust(len(indent) + 32) + f"  # {p.description}").rstrip()
            for p in parameters(cls)]


def defaults_yaml(cls: type, command: str) -> str:
    """A YAML mapping of a config's defaults, each with its comment (`command` regenerates it)."""
    header = [f"# Defaults of {cls.__module__}.{cls.__name__}, generated by `{command}`;",
              "# copy it, edit and pass the copy to load_config."]
    return "\n".join(header + _lines(cls, "")) + "\n"


def ros_params_yaml(cls: type, node: str, command: str) -> str:
    """A ROS params file (`--params-file`) of a node's parameters with their defaults and comments."""
    header = [f"# Parameters of the {node} node (defaults of {cls.__module__}.{cls.__name__}), generated by",
              f"# `{command}`. Use: {node} --params-file THIS_FILE",
              f"# (/** applies them to the node under any namespace: /{node}, /actor_0/{node}, ...)",
              "/**:", "  ros__parameters:"]
    return "\n".join(header + _lines(cls, "    ")) + "\n"
