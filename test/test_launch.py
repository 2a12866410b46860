"""sugarl-launch: config checks, overrides, what it starts, and ros2 launch's process semantics."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from launch_run import alive
from sugarl_ros.tools.launch import ConfigError, Launcher, apply_override, load, parse_config

TEST_DIR = Path(__file__).resolve().parent
REPO = TEST_DIR.parent


def write(tmp_path: Path, config: dict) -> Path:
    path = tmp_path / "launch.yaml"
    path.write_text(yaml.safe_dump(config))
    return path


def launch(tmp_path: Path, config: dict, *args: str) -> subprocess.Popen:
    config = dict(config, runs_dir=str(tmp_path / "runs"))
    env = dict(os.environ, PYTHONPATH=f"{TEST_DIR}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    return subprocess.Popen([sys.executable, "-m", "sugarl_ros.tools.launch", str(write(tmp_path, config)), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, cwd=REPO)


def stub(name: str, **spec) -> dict:
    return dict(name=name, module="stub_nodes", **spec)


@pytest.mark.parametrize("config, words", [
    ({"nodes": [{"name": "sim_bridge", "respawn_dely": 1}]}, ["respawn_dely"]),
    ({"nodes": [{"name": "camera_driver"}]}, ["camera_driver", "executable"]),
    ({"actors": "two", "nodes": [{"name": "pvm_node"}]}, ["actors", "int"]),
    ({"nodes": [{"name": "pvm_node", "role": "both"}]}, ["role"]),
    ({"nodes": [{"name": "pvm_node"}, {"name": "pvm_node"}]}, ["two nodes"]),
    ({"nodes": []}, ["nodes"]),
])
def test_a_bad_config_names_the_key(config, words):
    with pytest.raises(ConfigError) as err:
        parse_config(config, "x.yaml")
    for word in words:
        assert word in str(err.value)


def test_overrides_reach_top_level_values_and_node_parameters_by_node_name():
    raw = {"actors": 1, "nodes": [{"name": "recorder", "parameters": {"max_episodes": 0}}]}
    apply_override(raw, "actors=2")
    apply_override(raw, "nodes.recorder.parameters.max_episodes=5")
    apply_override(raw, "nodes.recorder.respawn=true")
    assert raw == {"actors": 2, "nodes": [{"name": "recorder", "parameters": {"max_episodes": 5}, "respawn": True}]}
    for bad in ("actors", "nodes.camera.parameters.x=1"):
        with pytest.raises(ConfigError):
            apply_override(raw, bad)


def test_actor_groups_get_namespaces_their_own_clock_seeds_and_only_selects_a_role(tmp_path):
    _, cfg = load(str(REPO / "configs" / "collect.yaml"), ["actors=2", "seed=10", f"runs_dir={tmp_path}"])
    cfg.nodes.append(parse_config({"nodes": [{"name": "trainer", "role": "learner"}]}, "t").nodes[0])
    procs = Launcher(cfg).plan()
    assert [p.label for p in procs] == [f"actor_{k}/{n}" for n in ("sim_bridge", "pvm_node", "policy_node", "recorder")
                                        for k in (0, 1)] + ["trainer"]
    bridge1 = next(p for p in procs if p.label == "actor_1/sim_bridge")
    assert ["-r", "__ns:=/actor_1"] == bridge1.command[bridge1.command.index("__ns:=/actor_1") - 1:][:2]
    assert "/clock:=/actor_1/clock" in bridge1.command and "use_sim_time:=true" not in bridge1.command
    policy1 = next(p for p in procs if p.label == "actor_1/policy_node")
    assert "use_sim_time:=true" in policy1.command
    params = yaml.safe_load(Path(bridge1.command[bridge1.command.index("--params-file") + 1]).read_text())
    assert params["/actor_1/sim_bridge"]["ros__parameters"]["seed"] == 11
    recorder = yaml.safe_load((tmp_path / "collect" / "params" / "actor_1.recorder.yaml").read_text())
    assert recorder["/actor_1/recorder"]["ros__parameters"]["bag_dir"] == str((tmp_path / "collect").resolve() / "bags" / "actor_1")
    trainer = next(p for p in procs if p.label == "trainer")
    assert not any(a.startswith("__ns") for a in trainer.command)
    assert [p.label for p in Launcher(cfg, only="learner").plan()] == ["trainer"]
    assert len(Launcher(cfg, only="actors").plan()) == 8


def test_a_failing_required_node_is_respawned_up_to_its_retries_then_ends_the_launch_with_its_code(tmp_path):
    config = {"name": "fails", "nodes": [stub("fail", required=True, respawn=True, respawn_delay=0.1, respawn_max_retries=2),
                                          stub("idle")]}
    proc = launch(tmp_path, config)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 3, out
    assert out.count("[actor_0/fail] failing on purpose") == 3, out
    assert "[actor_0/idle] idle up" in out
    log = (tmp_path / "runs" / "fails" / "logs" / "actor_0.fail.log").read_text()
    assert log.count(" start ") == 3 and log.count("failing on purpose") == 3


def test_ctrl_c_escalates_to_sigterm_and_sigkill_and_leaves_no_process_behind(tmp_path):
    proc = launch(tmp_path, {"name": "stubborn", "nodes": [stub("stubborn"), stub("idle")]})
    pids_file = tmp_path / "runs" / "stubborn" / "pids.json"
    end = time.monotonic() + 30
    while time.monotonic() < end:
        pids = yaml.safe_load(pids_file.read_text()) if pids_file.exists() else {}
        if len([p for p in pids.values() if p]) == 2:
            break
        time.sleep(0.05)
    time.sleep(1.0)     # both are up and printing
    start = time.monotonic()
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=30)
    took = time.monotonic() - start
    assert 9 < took < 15, f"{took:.1f} s: SIGINT, 5 s, SIGTERM, 5 s, SIGKILL\n{out}"
    assert "SIGTERM" in out and "SIGKILL" in out
    assert proc.returncode == 1, "a node that had to be killed is a failure"
    assert not [p for p in pids.values() if p and alive(p)]


def test_sigterm_stops_the_launch_and_whatever_a_node_left_in_its_process_group(tmp_path):
    proc = launch(tmp_path, {"name": "parent", "nodes": [stub("parent")]})
    child, out = None, ""
    end = time.monotonic() + 30
    while child is None and time.monotonic() < end:
        line = proc.stdout.readline()
        out += line
        if "] child " in line:
            child = int(line.rsplit(" ", 1)[1])
    assert child and alive(child), out
    proc.send_signal(signal.SIGTERM)
    rest, _ = proc.communicate(timeout=30)
    assert "SIGTERM: stopping every node" in rest, out + rest
    assert not alive(child), "a child the node left behind outlived the launcher"


@pytest.mark.parametrize("args, word", [(["--set", "actors"], "key=value"), (["--only", "learner"], "nothing to start")])
def test_bad_command_lines_exit_with_2(tmp_path, args, word):
    proc = launch(tmp_path, {"name": "bad", "nodes": [stub("idle")]}, *args)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 2 and word in out, out
