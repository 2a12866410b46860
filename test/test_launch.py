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
from sugarl_ros.tools.launch import ConfigError, Launcher, NodeSpec, apply_override, container_spec, load, parse_config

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
    ({"nodes": [{"name": "pvm_node", "container": "c"}, {"name": "trainer", "role": "learner", "container": "c"}]},
     ["container 'c'", "roles"]),
    ({"nodes": [{"name": "pvm_node", "container": "recorder"}, {"name": "recorder"}]}, ["container 'recorder'", "no node"]),
])
def test_a_bad_config_names_the_key(config, words):
    with pytest.raises(ConfigError) as err:
        parse_config(config, "x.yaml")
    for word in words:
        assert word in str(err.value)


@pytest.mark.parametrize("config", sorted((REPO / "configs").glob("*.yaml")), ids=lambda p: p.name)
def test_every_shipped_config_is_one_the_launcher_accepts(config):
    """paper_lift.yaml named its trainer `paper_lifter` (no such executable) and nothing noticed."""
    _, cfg = load(str(config), [])
    assert {"sim_bridge", "camera_adapter"} & {n.executable for n in cfg.nodes}, "no source of observations"
    assert all(n.executable == "trainer" for n in cfg.nodes if n.role == "learner")


def test_a_plain_name_sets_a_shared_value_and_a_shared_switch_leaves_a_node_out():
    """configs/deploy.yaml's `--set checkpoint=... --set record=true`: a name of the shared block alone sets it for
    every node; `enabled: "{shared.record}"` adds the recorder only when asked; a name the config has not is named."""
    from sugarl_ros.core.launch_config import parameters_of

    deploy = str(REPO / "configs" / "deploy.yaml")
    _, cfg = load(deploy, ["checkpoint=/x/agent.pt", "image_topic=/cam/image_raw"])
    assert parameters_of(cfg, "policy_node")["checkpoint"] == "/x/agent.pt" and "recorder" not in {n.name for n in cfg.nodes}
    assert parameters_of(cfg, "camera_adapter")["image_topic"] == "/cam/image_raw"
    assert "image_topic" not in parameters_of(cfg, "command_output"), "it times the adapter's own images (frames_topic)"
    assert parameters_of(cfg, "command_output")["joint_state_topic"] == "/joint_states", \
        "a position output learns where the head is from ros2_control's JointState, unless told otherwise"
    _, cfg = load(deploy, ["joint_state_topic=/head/joint_states"])
    assert {parameters_of(cfg, n)["joint_state_topic"] for n in ("command_output", "camera_adapter")} == {"/head/joint_states"}
    _, cfg = load(deploy, ["record=true"])
    assert "recorder" in {n.name for n in cfg.nodes} and "record" not in parameters_of(cfg, "recorder")
    with pytest.raises(ConfigError, match="--set recrd: neither a key of the launch config"):
        load(deploy, ["recrd=true"])
    with pytest.raises(ConfigError, match="enabled must be bool"):
        load(deploy, ["record=maybe"])


def test_overrides_reach_top_level_values_and_node_parameters_by_node_name():
    raw = {"actors": 1, "nodes": [{"name": "recorder", "parameters": {"max_episodes": 0}}]}
    apply_override(raw, "actors=2")
    apply_override(raw, "nodes.recorder.parameters.max_episodes=5")
    apply_override(raw, "nodes.recorder.respawn=true")
    assert raw == {"actors": 2, "nodes": [{"name": "recorder", "parameters": {"max_episodes": 5}, "respawn": True}]}
    for bad in ("actors", "nodes.camera.parameters.x=1"):
        with pytest.raises(ConfigError):
            apply_override(raw, bad)


def test_shared_parameters_reach_every_node_that_declares_them_and_a_nodes_own_value_wins(tmp_path):
    from sugarl_ros.core.launch_config import parameters_of

    config = {"shared": {"backend": "atari", "atari_game": "boxing", "dqn_lr": 0.001},
              "nodes": [{"name": "sim_bridge"}, {"name": "policy_node", "parameters": {"atari_game": "pong"}},
                        {"name": "recorder"}]}
    _, cfg = load(str(write(tmp_path, config)), ["shared.atari_game=breakout"])
    assert parameters_of(cfg, "sim_bridge") == {"backend": "atari", "atari_game": "breakout"}   # no dqn_lr: not its
    assert parameters_of(cfg, "policy_node") == {"backend": "atari", "atari_game": "pong", "dqn_lr": 0.001}
    assert parameters_of(cfg, "recorder") == {}
    with pytest.raises(ConfigError, match=r"shared parameters \['atari_gmae'\] are declared by no node"):
        load(str(write(tmp_path, dict(config, shared={"atari_gmae": "boxing"}))), [])


def test_a_profile_fills_the_shared_block_under_the_configs_own_values_and_reaches_the_pvm_node(tmp_path):
    """atari_boxing.yaml's `profile`: each switch of the atari backend's paper profile reaches every node that
    declares it, the pvm node's PVM through {shared.NAME}; a value the config shares itself wins."""
    from sugarl_ros.core.backends.atari import PAPER
    from sugarl_ros.core.launch_config import parameters_of

    config = str(REPO / "configs" / "atari_boxing.yaml")
    for profile, coins in (("ours", "per_head"), ("paper", "one")):
        _, cfg = load(config, [f"profile={profile}", f"runs_dir={tmp_path}"])
        policy, pvm = parameters_of(cfg, "policy_node"), parameters_of(cfg, "pvm_node")
        assert policy["dqn_coins"] == parameters_of(cfg, "trainer")["dqn_coins"] == coins
        assert (pvm["pvm_mode"], pvm["frame_stack"]) == (policy["dqn_pvm_mode"], policy["dqn_frame_stack"])
        if profile == "paper":
            assert all(policy[f"{s.settings}_{s.name}"] == s.paper for s in PAPER)
            assert parameters_of(cfg, "sim_bridge")["atari_frame_history"] == 4
            Launcher(cfg).plan()   # the params files the nodes read: the pvm node's typed values, substituted
            written = yaml.safe_load((tmp_path / "atari_boxing" / "params" / "actor_0.pvm_node.yaml").read_text())
            assert written["/actor_0/pvm_node"]["ros__parameters"] == {"pvm_mode": "max", "frame_stack": 3}
    _, cfg = load(config, ["profile=paper", "shared.dqn_coins=per_head"])
    assert parameters_of(cfg, "policy_node")["dqn_coins"] == "per_head" and parameters_of(cfg, "policy_node")["dqn_bf16"] is False
    with pytest.raises(ConfigError, match="backend atari has no profile 'papers' \\(its profiles: ours, paper\\)"):
        load(config, ["profile=papers"])
    with pytest.raises(ConfigError, match="profile paper needs shared.backend"):
        load(str(REPO / "configs" / "collect.yaml"), ["profile=paper"])
    with pytest.raises(ConfigError, match=r"node pvm_node: \{shared.dqn_frame_stack\}, \{shared.dqn_pvm_mode\} names no shared"):
        load(config, ["profile="])   # no profile: nothing gives the pvm node's PVM


SEPARATE = [f"nodes.{n}.container=" for n in ("sim_bridge", "pvm_node", "policy_node")]   # one process per node


def test_actor_groups_get_namespaces_their_own_clock_seeds_and_only_selects_a_role(tmp_path):
    _, cfg = load(str(REPO / "configs" / "collect.yaml"), ["actors=2", "seed=10", f"runs_dir={tmp_path}", *SEPARATE])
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


def test_a_container_is_one_process_per_group_with_each_nodes_own_name_parameters_and_sim_time(tmp_path):
    """collect.yaml composes the bridge, pvm and policy of each group into one process (container `loop`)."""
    _, cfg = load(str(REPO / "configs" / "collect.yaml"), ["actors=2", f"runs_dir={tmp_path}"])
    procs = Launcher(cfg).plan()
    assert [p.label for p in procs] == [f"actor_{k}/{n}" for n in ("loop", "recorder") for k in (0, 1)]
    loop1 = next(p for p in procs if p.label == "actor_1/loop")
    assert loop1.command[1:3] == ["-m", "sugarl_ros.ros.container"]
    nodes = [loop1.command[i + 1: i + 4] for i, a in enumerate(loop1.command) if a == "--node"]
    assert [(name, module) for name, module, _ in nodes] == [
        ("sim_bridge", "sim_bridge.node"), ("pvm_node", "sugarl_ros.nodes.pvm_node"), ("policy_node", "sugarl_ros.nodes.policy_node")]
    assert yaml.safe_load(Path(nodes[2][2]).read_text())["/actor_1/policy_node"]["ros__parameters"]["seed"] == 1
    sim_time = [loop1.command[i + 1] for i, a in enumerate(loop1.command) if a == "--sim-time"]
    assert sim_time == ["pvm_node", "policy_node"], "the bridge publishes the clock; the others run on it"
    assert loop1.command[loop1.command.index("--ros-args"):] == ["--ros-args", "-r", "__ns:=/actor_1", "-r", "/clock:=/actor_1/clock"]
    assert loop1.spec.required and loop1.spec.respawn, "the bridge is required and respawns (its state_file keeps its clock)"


def test_a_containers_process_settings_combine_its_nodes_conservatively():
    members = [NodeSpec("a", respawn=True, respawn_delay=0.5, respawn_max_retries=-1),
               NodeSpec("b", required=True, respawn=True, respawn_delay=2.0, respawn_max_retries=3)]
    spec = container_spec("c", members)
    assert (spec.required, spec.respawn, spec.respawn_delay, spec.respawn_max_retries) == (True, True, 2.0, 3)
    assert not container_spec("c", [*members, NodeSpec("d")]).respawn, "one node that must not restart holds them all"


def test_composed_nodes_share_a_process_keep_their_own_names_and_parameters_and_a_bad_one_ends_it_with_2(tmp_path):
    config = {"name": "composed", "nodes": [stub("hello", container="c", parameters={"word": "hi"}),
                                             stub("there", container="c", sim_time=False, parameters={"word": "you"}),
                                             stub("idle")]}
    proc = launch(tmp_path, config)
    lines, end = [], time.monotonic() + 60
    while sum("says" in line for line in lines) < 2 and time.monotonic() < end:
        lines.append(proc.stdout.readline())
    proc.send_signal(signal.SIGINT)
    out = "".join(lines) + proc.communicate(timeout=30)[0]
    pids = yaml.safe_load((tmp_path / "runs" / "composed" / "pids.json").read_text())
    assert set(pids) == {"actor_0/c", "actor_0/idle"}, pids
    said = {line.split(" says ")[0].split()[-1]: line for line in out.splitlines() if "says" in line}
    assert "in pid" in said["/actor_0/hello"] and "says hi" in said["/actor_0/hello"], out
    assert "says you" in said["/actor_0/there"], out
    pid_of = lambda line: line.split("in pid ")[1].split()[0]  # noqa: E731
    assert pid_of(said["/actor_0/hello"]) == pid_of(said["/actor_0/there"]), "both nodes run in the container's process"
    assert "use_sim_time True" in said["/actor_0/hello"] and "use_sim_time False" in said["/actor_0/there"]
    assert proc.returncode == 0, out

    bad = {"name": "bad", "nodes": [stub("hello", container="c", required=True, parameters={"word": "bad"}),
                                     stub("there", container="c")]}
    proc = launch(tmp_path, bad)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 2 and "must not be 'bad'" in out, out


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
    assert 14 < took < 20, f"{took:.1f} s: SIGINT, 5 s, the recorders' SIGINT (none), 5 s, SIGTERM, 5 s, SIGKILL\n{out}"
    assert "SIGTERM" in out and "SIGKILL" in out
    assert proc.returncode == 1, "a node that had to be killed is a failure"
    assert not [p for p in pids.values() if p and alive(p)]


def test_ctrl_c_stops_the_recorders_only_after_the_nodes_whose_steps_they_record(tmp_path):
    """A step made while the bag was closing would be lost: the recorder gets its SIGINT once the others
    (here one that takes 1 s to stop) have ended."""
    proc = launch(tmp_path, {"name": "order", "nodes": [stub("recorder"), stub("slow")]})
    out, end = "", time.monotonic() + 30
    while not ("recorder up" in out and "slow up" in out) and time.monotonic() < end:
        out += proc.stdout.readline()
    proc.send_signal(signal.SIGINT)
    rest, _ = proc.communicate(timeout=30)
    stopped = {line.split()[1]: float(line.split()[-1]) for line in rest.splitlines() if " stopped at " in line}
    assert set(stopped) == {"recorder", "slow"}, out + rest
    assert stopped["recorder"] >= stopped["slow"], f"the recorder stopped first: {stopped}"
    assert proc.returncode == 0, rest


def test_every_node_has_10_s_after_ctrl_c_before_sigterm_even_when_the_recorders_stop_at_once(tmp_path):
    """A trainer saving its checkpoint and plotting on a loaded machine may take over 5 s: the recorders'
    SIGINT (5 s after the first, as it still runs) does not bring its SIGTERM forward."""
    proc = launch(tmp_path, {"name": "patient", "nodes": [stub("recorder"), stub("patient")]})
    out, end = "", time.monotonic() + 30
    while not ("recorder up" in out and "patient up" in out) and time.monotonic() < end:
        out += proc.stdout.readline()
    start = time.monotonic()
    proc.send_signal(signal.SIGINT)
    rest, _ = proc.communicate(timeout=30)
    stopped = {line.split()[1]: float(line.split()[-1]) for line in rest.splitlines() if " stopped at " in line}
    assert set(stopped) == {"recorder", "patient"} and "SIGTERM" not in rest, out + rest
    assert 4 < stopped["recorder"] - start < 6.5 and stopped["patient"] - start > 6.5, f"{stopped} from {start}"
    assert proc.returncode == 0, rest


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


def test_a_launcher_killed_outright_takes_its_nodes_with_it(tmp_path):
    """SIGKILL (the OOM killer, a dead sweep worker) gives the launcher no time to stop its nodes: each node
    gets SIGTERM when it dies (the lifeline every node starts behind), so none runs on unwatched."""
    proc = launch(tmp_path, {"name": "orphans", "nodes": [stub("idle"), stub("recorder")]})
    pids_file = tmp_path / "runs" / "orphans" / "pids.json"
    out, end = "", time.monotonic() + 30
    while not ("recorder up" in out and "idle up" in out) and time.monotonic() < end:
        out += proc.stdout.readline()
    pids = [p for p in yaml.safe_load(pids_file.read_text()).values() if p]
    assert len(pids) == 2 and all(alive(p) for p in pids), out
    proc.kill()
    proc.wait(timeout=10)
    end = time.monotonic() + 10
    while any(alive(p) for p in pids) and time.monotonic() < end:
        time.sleep(0.05)
    assert not [p for p in pids if alive(p)], "a node outlived its launcher's SIGKILL"


def test_an_experiment_killed_outright_stops_its_launch_and_the_launchs_nodes(tmp_path):
    """sugarl-experiment's launch gets SIGTERM when the experiment dies (a sweep's dead worker, kill -9): it
    stops its nodes in their order, and nothing of the killed experiment runs on."""
    from sugarl_ros.core.supervisor import live_launches

    config = write(tmp_path, {"name": "exp", "nodes": [stub("idle"), stub("recorder")]})
    env = dict(os.environ, PYTHONPATH=f"{TEST_DIR}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    out = tmp_path / "exp"
    proc = subprocess.Popen([sys.executable, "-m", "sugarl_ros.tools.experiment", str(config), "--seeds", "0", "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, cwd=REPO)
    pids_file, end = out / "seed_0" / "pids.json", time.monotonic() + 30
    started = lambda: [p for p in yaml.safe_load(pids_file.read_text()).values() if p] if pids_file.exists() else []  # noqa: E731
    while time.monotonic() < end and len(started()) < 2:
        time.sleep(0.05)
    (launcher,) = [e["pid"] for e in live_launches(out)]
    nodes = [p for p in yaml.safe_load(pids_file.read_text()).values() if p]
    proc.kill()
    proc.wait(timeout=10)
    end = time.monotonic() + 20
    while any(alive(p) for p in [launcher, *nodes]) and time.monotonic() < end:
        time.sleep(0.1)
    assert not [p for p in [launcher, *nodes] if alive(p)], "the killed experiment's launch or a node runs on"
    assert "SIGTERM: stopping every node" in (out / "seed_0" / "launch.log").read_text()


@pytest.mark.parametrize("args, word", [(["--set", "actors"], "key=value"), (["--only", "learner"], "nothing to start")])
def test_bad_command_lines_exit_with_2(tmp_path, args, word):
    proc = launch(tmp_path, {"name": "bad", "nodes": [stub("idle")]}, *args)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 2 and word in out, out


def test_the_launcher_says_when_a_container_overrules_its_nodes_restart_settings(tmp_path):
    """Nodes that respawn on their own, in the container of a required node that does not respawn, cannot:
    the launch says so once, naming them and the way out."""
    config = {"name": "held", "actors": 2, "runs_dir": str(tmp_path),
              "nodes": [stub("bridge", container="loop", required=True), stub("pvm_node", container="loop", respawn=True),
                        stub("policy_node", container="loop", respawn=True)]}
    cfg = parse_config(config, "held.yaml")
    out = []

    class Lines:
        def write(self, text):
            out.append(text)

        def flush(self):
            pass

    Launcher(cfg, out=Lines()).plan()
    said = "".join(out)
    assert said.count("container loop:") == 1, said
    assert "pvm_node, policy_node" in said and "does not respawn" in said and "container=" in said
    with pytest.raises(ConfigError, match="non-empty name"):
        parse_config({"nodes": [{"name": None, "module": "stub_nodes"}]}, "x.yaml")


def _until(proc: subprocess.Popen, *words: str, timeout: float = 60) -> str:
    """The launch's output until every word is in it (each node up: a SIGINT while a node still imports
    rclpy fails it)."""
    out, end = "", time.monotonic() + timeout
    while not all(w in out for w in words) and time.monotonic() < end and proc.poll() is None:
        out += proc.stdout.readline()
    assert all(w in out for w in words), out
    return out


def _stop(proc: subprocess.Popen) -> str:
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out
    return out


def test_a_second_launch_is_a_fresh_run_keeping_the_first_and_resume_or_a_running_launch_continue_it(tmp_path):
    """A rerun of `make demo` resumed the finished run without a word: a launch now starts fresh, the
    previous run kept as <name>.1, unless --resume; a launch running there (another role) is joined."""
    config = {"name": "again", "nodes": [stub("idle"), stub("learning", role="learner")]}
    run_dir = tmp_path / "runs" / "again"
    learner = launch(tmp_path, config, "--only", "learner")
    first = _until(learner, "learning up")
    assert f"fresh run in {run_dir}" in first, first
    actors = launch(tmp_path, config, "--only", "actors")
    joined = _until(actors, "idle up")
    assert f"joining the launch running in {run_dir}" in joined, joined
    second = launch(tmp_path, config)   # a whole second launch would write the same bags and checkpoints
    out, _ = second.communicate(timeout=60)
    assert second.returncode == 2 and f"a launch is running in {run_dir}" in out, out
    _stop(actors)
    again = launch(tmp_path, config, "--only", "actors")   # the learner still runs: its directory stays
    _until(again, "idle up")
    _stop(again), _stop(learner)
    assert not run_dir.with_name("again.1").exists(), "a running launch's directory was moved away"
    assert {"actor_0.idle.log", "learning.log"} <= {p.name for p in (run_dir / "logs").iterdir()}

    fresh = launch(tmp_path, config)
    said = _until(fresh, "idle up", "learning up")
    assert "the previous one there is kept as" in said and "again.1" in said, said
    _stop(fresh)
    kept = run_dir.with_name("again.1")
    assert (kept / "logs" / "learning.log").read_text().count(" start ") == 1, "the first run is kept whole"
    assert (kept / "logs" / "actor_0.idle.log").exists() and (kept / "config.yaml").exists()
    assert (run_dir / "logs" / "actor_0.idle.log").read_text().count(" start ") == 1, "the new run starts empty"

    resumed = launch(tmp_path, config, "--resume")
    said = _until(resumed, "idle up", "learning up")
    assert "resuming the run in" in said and "--resume" in said, said
    _stop(resumed)
    assert (run_dir / "logs" / "actor_0.idle.log").read_text().count(" start ") == 2, "--resume continues in the same directory"
    assert not run_dir.with_name("again.2").exists()
