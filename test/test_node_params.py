"""The pvm, policy, recorder, trainer, camera adapter and command output nodes: parameters from their config
dataclasses, shipped params files generated from them, and a misspelt or bad parameter ends the node with exit code 2 and its name."""
from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import pytest

from sugarl_ros.core.params import parameters

ROOT = Path(__file__).resolve().parents[1]
NODES = [  # (node module, config module, config class, params file)
    ("sugarl_ros.nodes.pvm_node", "sugarl_ros.core.pvm", "PvmConfig", "pvm_node.yaml"),
    ("sugarl_ros.nodes.policy_node", "sugarl_ros.core.policy", "PolicyConfig", "policy_node.yaml"),
    ("sugarl_ros.nodes.recorder", "sugarl_ros.core.recording", "RecorderConfig", "recorder.yaml"),
    ("sugarl_ros.nodes.trainer", "sugarl_ros.core.trainer", "TrainerConfig", "trainer.yaml"),
    ("sugarl_ros.nodes.camera_adapter", "sugarl_ros.core.camera_input", "AdapterConfig", "camera_adapter.yaml"),
    ("sugarl_ros.nodes.command_output", "sugarl_ros.core.pan_tilt", "OutputConfig", "command_output.yaml"),
]


@pytest.mark.parametrize("node, module, cls, shipped", NODES)
def test_the_shipped_params_file_is_generated_from_the_config_and_every_field_says_what_it_is(node, module, cls, shipped):
    config = importlib.import_module(module)
    assert (ROOT / "config" / shipped).read_text() == config.params_yaml(), \
        f"regenerate it: python -m {module} > config/{shipped}"
    assert all(p.description for p in parameters(getattr(config, cls)))


@pytest.mark.parametrize("node, module, cls, shipped", NODES)
def test_a_misspelt_or_bad_parameter_exits_with_2_naming_it(tmp_path, ros_domain, node, module, cls, shipped):
    typo = tmp_path / "typo.yaml"
    typo.write_text((ROOT / "config" / shipped).read_text() + "    frame_stak: 3\n")
    proc = subprocess.run([sys.executable, "-m", node, "--params-file", str(typo)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "frame_stak" in proc.stderr + proc.stdout, proc.stderr[-2000:]
    bad = {"sugarl_ros.nodes.pvm_node": "pvm_mode:=mean", "sugarl_ros.nodes.policy_node": "mode:=play",
           "sugarl_ros.nodes.recorder": "storage:=tape", "sugarl_ros.nodes.trainer": "device:=tpu",
           "sugarl_ros.nodes.camera_adapter": "pose_source:=gps", "sugarl_ros.nodes.command_output": "output:=serial"}[node]
    proc = subprocess.run([sys.executable, "-m", node, "--ros-args", "-p", bad], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and bad.split(":=")[0] in proc.stderr + proc.stdout, proc.stderr[-2000:]
