"""BridgeCore without ROS: every lockstep, free-run and bad-input rule of DESIGN.md's step semantics."""
import math

import numpy as np
import pytest

from sim_bridge.bridge import BridgeCore, InputRejected, episode_events, waiting_note
from sim_bridge.backends.robosuite import RobosuiteBackend
from sim_bridge.env import make_env

ZERO = np.zeros(7)
FORWARD = ((0.1, 0.0, 0.0), (0.0, 0.0, 0.0))          # 0.1 m/s forward: 0.01 m in a 0.1 s step


@pytest.fixture(scope="module")
def env():
    env = RobosuiteBackend(make_env(horizon=6))        # 3 agent steps an episode
    yield env
    env.close()


def core(env, **kwargs) -> BridgeCore:
    bridge = BridgeCore(env, **kwargs)
    bridge.reset(seed=0)
    return bridge


def moved(a, b) -> float:
    return float(np.linalg.norm(b.world_from_optical[:3, 3] - a.world_from_optical[:3, 3]))


def test_lockstep_steps_only_on_the_command_answering_the_pending_observation(env):
    bridge = core(env)
    first = bridge.last
    (second,) = bridge.on_motor(ZERO, first.stamp_ns, now=0.0)
    assert second.step == 1 and second.stamp_ns == first.stamp_ns + 100_000_000
    for stale in (first.stamp_ns, second.stamp_ns + 1, second.stamp_ns - 1):     # previous, unknown
        with pytest.raises(InputRejected, match="does not match the pending observation") as err:
            bridge.on_motor(ZERO, stale, now=0.0)
        assert err.value.kind == "motor_stale_stamp"
    assert bridge.last is second and bridge.counters.rejected_motor_commands == 3
    assert bridge.counters.reasons["motor_stale_stamp"] == 3


def test_the_latest_twist_since_the_observation_moves_the_camera_and_only_for_that_step(env):
    bridge = core(env)
    start = bridge.last
    bridge.on_twist((0.05, 0.0, 0.0), (0.0, 0.0, 0.0), now=0.0)
    bridge.on_twist(*FORWARD, now=0.0)                                           # the latest one counts
    (after,) = bridge.on_motor(ZERO, start.stamp_ns, now=0.0)
    assert moved(start, after) == pytest.approx(0.01, abs=1e-9)
    np.testing.assert_allclose(after.sensory_action, [1, 0, 0, 0, 0], atol=1e-9)
    (held,) = bridge.on_motor(ZERO, after.stamp_ns, now=0.0)                    # no Twist since: holds still
    assert moved(after, held) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(held.sensory_action, np.zeros(5))


def test_a_twist_from_before_an_episode_start_does_not_answer_its_first_observation(env):
    bridge = core(env)
    bridge.on_twist(*FORWARD, now=0.0)
    first = bridge.reset(seed=1)
    (after,) = bridge.on_motor(ZERO, first.stamp_ns, now=0.0)
    assert moved(first, after) == pytest.approx(0.0, abs=1e-12)


def test_an_episode_end_resets_at_once_with_a_later_stamp_and_without_auto_reset_waits(env):
    bridge = core(env)
    out = []
    while len(out) < 2:
        out = bridge.on_motor(ZERO, bridge.last.stamp_ns, now=0.0)
    last, first = out
    assert last.truncated and not last.terminated and last.step == 3
    assert (first.step, first.episode_id, first.truncated) == (0, last.episode_id + 1, False)
    assert first.stamp_ns > last.stamp_ns, "sim time never goes back, also not at a reset"
    held = core(env, auto_reset=False)
    for _ in range(3):
        out = held.on_motor(ZERO, held.last.stamp_ns, now=0.0)
    assert len(out) == 1 and out[0].truncated
    with pytest.raises(InputRejected, match="sim/reset") as err:      # refused and counted, never fatal
        held.on_motor(ZERO, held.last.stamp_ns, now=0.0)
    assert err.value.kind == "motor_episode_over" and held.counters.rejected_motor_commands == 1
    first = held.reset(seed=0)
    assert len(held.on_motor(ZERO, first.stamp_ns, now=0.0)) == 1
    free = core(env, mode="free_run", auto_reset=False)
    ticks = [len(free.free_run_tick(now=float(t), timeout=0.5)) for t in range(5)]
    assert ticks == [1, 1, 1, 0, 0], "free-run waits for sim/reset after the episode's end"


def test_bad_motor_commands_are_rejected_or_clipped_and_counted(env):
    bridge = core(env)
    stamp = bridge.last.stamp_ns
    for action, kind in ((np.zeros(3), "motor_wrong_length"), (np.array([np.nan] + [0.0] * 6), "motor_not_finite"),
                         (np.array([np.inf] + [0.0] * 6), "motor_not_finite")):
        with pytest.raises(InputRejected) as err:
            bridge.on_motor(action, stamp, now=0.0)
        assert err.value.kind == kind
    assert bridge.last.stamp_ns == stamp, "a rejected command never steps"
    (obs,) = bridge.on_motor(np.full(7, 3.0), stamp, now=0.0)
    np.testing.assert_allclose(obs.motor_action, np.ones(7))
    c = bridge.counters
    assert (c.rejected_motor_commands, c.clipped_motor_commands) == (3, 1)


@pytest.mark.parametrize("linear, angular, kind", [((np.nan, 0, 0), (0, 0, 0), "cmd_vel_not_finite"),
                                                   ((0, 0, 0), (0, 0, np.inf), "cmd_vel_not_finite"),
                                                   ((0.1, 0, 0), (0.3, 0, 0), "cmd_vel_roll")])
def test_bad_twists_are_rejected_counted_and_never_applied(env, linear, angular, kind):
    bridge = core(env)
    start = bridge.last
    with pytest.raises(InputRejected) as err:
        bridge.on_twist(linear, angular, now=0.0)
    assert err.value.kind == kind and bridge.counters.rejected_cmd_vel == 1
    (after,) = bridge.on_motor(ZERO, start.stamp_ns, now=0.0)
    assert moved(start, after) == pytest.approx(0.0, abs=1e-12)


def test_the_applied_motion_reports_the_clamp_to_the_limits(env):
    bridge = core(env)
    start = bridge.last
    bridge.on_twist((5.0, 0.0, 0.0), (0.0, 0.0, 2.0), now=0.0)             # far above 0.01 m and 5 deg a step
    (after,) = bridge.on_motor(ZERO, start.stamp_ns, now=0.0)
    np.testing.assert_allclose(after.sensory_action, [1, 0, 0, 1, 0], atol=1e-9)
    np.testing.assert_allclose(after.camera_delta, [0.01, 0, 0, math.radians(5), 0], atol=1e-9)


def test_free_run_ticks_with_the_latest_commands_and_stale_ones_count_as_zero(env):
    bridge = core(env, mode="free_run")
    start = bridge.last
    assert bridge.on_motor(np.ones(7), stamp_ns=0, now=10.0) == [], "free-run keeps the command for the next tick"
    bridge.on_twist(*FORWARD, now=10.0)
    (fresh,) = bridge.free_run_tick(now=10.2, timeout=0.5)
    assert moved(start, fresh) == pytest.approx(0.01, abs=1e-9)
    np.testing.assert_allclose(fresh.motor_action, np.ones(7))
    (again,) = bridge.free_run_tick(now=10.4, timeout=0.5)                  # still fresh: applied again
    assert moved(fresh, again) == pytest.approx(0.01, abs=1e-9)
    stale = bridge.free_run_tick(now=10.6, timeout=0.5)[0]                 # older than cmd_timeout: zero
    assert moved(again, stale) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(stale.motor_action, ZERO)


def test_a_reset_forgets_the_commands_and_a_free_run_auto_reset_keeps_them(env):
    bridge = core(env, mode="free_run")
    bridge.on_twist(*FORWARD, now=0.0)
    bridge.reset(seed=1)                                                    # sim/reset
    start = bridge.last
    (after,) = bridge.free_run_tick(now=0.1, timeout=0.5)
    assert moved(start, after) == pytest.approx(0.0, abs=1e-12)
    bridge.on_twist(*FORWARD, now=1.0)
    out = []
    for t in range(2):                                                      # steps 2 and 3 of 3
        out = bridge.free_run_tick(now=1.0 + 0.1 * t, timeout=0.5)
    assert len(out) == 2                                                    # episode end, auto-reset
    (moving,) = bridge.free_run_tick(now=1.35, timeout=0.5)
    assert moved(out[1], moving) == pytest.approx(0.01, abs=1e-9), "the joystick is still held"


def test_every_episode_end_and_start_is_told_with_its_length_and_cause(env):
    bridge = core(env, mode="free_run")
    assert episode_events([bridge.last], bridge.step_duration, "bridge start") == [
        "episode 0 started (bridge start): the camera is back at its start view"]
    told = [e for t in range(3) for e in episode_events(bridge.free_run_tick(now=0.1 * t, timeout=0.5), bridge.step_duration,
                                                         "auto_reset")]
    assert told == ["episode 0 ended: truncated after 3 steps (0.3 s of sim time)",
                    "episode 1 started (auto_reset): the camera is back at its start view"], told
    assert episode_events(bridge.free_run_tick(now=0.4, timeout=0.5), bridge.step_duration, "auto_reset") == []
    cut = bridge.last
    assert episode_events([bridge.reset(seed=2)], bridge.step_duration, "sim/reset", cut) == [
        "episode 1 ended: cut by sim/reset after 1 steps (0.1 s of sim time)",
        "episode 2 started (sim/reset): the camera is back at its start view"]


def test_an_unknown_mode_is_refused_with_its_name(env):
    with pytest.raises(ValueError, match="mode"):
        BridgeCore(env, mode="sometimes")


def test_parameters_yaml_and_readme_list_come_from_the_bridge_config():
    """A field added to BridgeConfig (or a backend's settings, CameraLimits, RenderSettings) becomes a node parameter,
    and these checks fail until config/sim_bridge.yaml and the README list are regenerated with it."""
    import re
    from pathlib import Path

    from sim_bridge.bridge import BridgeConfig, params_yaml
    from sugarl_ros.core.params import from_parameters, parameters

    root = Path(__file__).resolve().parents[1]
    assert (root / "config" / "sim_bridge.yaml").read_text() == params_yaml(), \
        "regenerate it: python -m sim_bridge.bridge > config/sim_bridge.yaml"
    names = [p.name for p in parameters(BridgeConfig)]
    assert all(p.description for p in parameters(BridgeConfig)), "every field has a comment (its description)"
    readme = (root / "README.md").read_text()
    listed = re.search(r"Parameters \(the fields of `sim_bridge.bridge.BridgeConfig`.*?\): (.*?)\.\n", readme, re.S)
    assert listed and re.findall(r"`(\w+)`", listed.group(1)) == names
    config = from_parameters(BridgeConfig, {"camera_workspace_max": [1, 2, 3], "control_freq": 10, "mode": "free_run"})
    settings = config.backends.robosuite
    assert settings.camera.workspace_max == (1.0, 2.0, 3.0) and settings.control_freq == 10.0
    with pytest.raises(ValueError, match="workspace_min"):
        from_parameters(BridgeConfig, {"workspace_min": [0, 0, 0]})      # old names are the node's job
    for name, value in (("publish_depth", "false"), ("render_shadows", 1), ("image_width", 84.0), ("control_freq", "fast"),
                        ("camera_workspace_max", [1, "2", 3]), ("task", 3)):
        with pytest.raises(ValueError, match=f"parameter {name} must be of type"):
            from_parameters(BridgeConfig, {name: value})


def test_a_restarted_bridge_goes_on_from_its_sim_clock_and_episode_count(env, tmp_path):
    """With state_file a respawned bridge (e.g. after SIGKILL) never repeats a stamp or an episode id:
    its first observation is one step after the last one published, in the next episode."""
    state = tmp_path / "bridge_state.json"
    first = core(env, state_file=str(state))
    last = first.last
    for _ in range(2):
        (last,) = first.on_motor(ZERO, last.stamp_ns, now=0.0)
    again = core(env, state_file=str(state))                 # nothing closed: as after a SIGKILL
    assert again.last.stamp_ns == last.stamp_ns + 100_000_000
    assert (again.last.episode_id, again.last.step) == (last.episode_id + 1, 0)
    fresh = core(env)
    assert fresh.last.stamp_ns == 100_000_000 and fresh.last.episode_id == 0
    state.write_text("{not json")
    with pytest.raises(ValueError, match="bridge_state.json is damaged"):
        core(env, state_file=str(state))


# --- backend atari ---------------------------------------------------------------------------------------
def atari_core(sensory_mode: str = "absolute", **kwargs):
    from sim_bridge.atari_env import AtariConfig
    from sim_bridge.backends.atari import AtariBackend

    env = AtariBackend.make(AtariConfig(game="boxing", fovea=30, sensory_mode=sensory_mode), seed=2)
    return core(env, **kwargs)


def test_atari_lockstep_steps_on_a_game_action_and_the_cell_or_move_sent_since_the_observation():
    from sim_bridge.atari_env import ActiveAtariEnv, AtariConfig
    from sim_bridge.backends.atari import AtariBackend
    from sugarl_ros.core.fovea import MOVE_NAMES, option_to_twist

    bridge = atari_core()
    first = bridge.last
    assert first.rgb.shape == (84, 84, 1) and first.depth is None
    assert first.world_from_optical[:2, 3].tolist() == [27.0, 27.0]   # column, row of the centre start view
    assert first.stamp_ns == round(4 / 60 * 1e9)                       # one agent step: 4 frames at 60 Hz
    bridge.on_sensory("camera/cell", 7, now=0.0)
    (moved,) = bridge.on_motor(np.array([3.0]), first.stamp_ns, now=0.0)
    row, col = bridge.env.grid.positions[7]
    assert moved.sensory_action.tolist() == [7, row, col, 0, 0] and moved.motor_action.tolist() == [3]
    assert moved.world_from_optical[:2, 3].tolist() == [col, row]
    assert (moved.rgb[row:row + 30, col:col + 30, 0] == bridge.env.env.frame[row:row + 30, col:col + 30, 0]).all()
    assert moved.rgb.sum() == moved.rgb[row:row + 30, col:col + 30].sum()   # zeros outside the crop
    (held,) = bridge.on_motor(np.array([0.0]), moved.stamp_ns, now=0.0)    # no cell since: the crop stays
    assert held.sensory_action.tolist() == [7, row, col, 0, 0]
    # through the bridge as through the env called directly: the same frames
    direct = ActiveAtariEnv(AtariConfig(game="boxing", fovea=30), seed=2)
    direct.reset(seed=0)
    obs = direct.step({"motor": 3, "sensory": 7})[0]
    assert (direct.canvas(obs) == moved.rgb).all()
    # relative mode: a Twist moves the crop, one function each way
    relative = atari_core("relative")
    start = relative.last
    relative.on_twist((0.0, *option_to_twist(MOVE_NAMES.index("up-left"))), (0.0, 0.0, 0.0), now=0.0)
    (after,) = relative.on_motor(np.array([1.0]), start.stamp_ns, now=0.0)
    assert after.world_from_optical[:2, 3].tolist() == [17.0, 17.0]          # 10 px up and left of (27, 27)
    assert MOVE_NAMES[int(after.sensory_action[0])] == "up-left"
    (stayed,) = relative.on_motor(np.array([1.0]), after.stamp_ns, now=0.0)
    assert stayed.sensory_action[0] == 0 and stayed.world_from_optical[:2, 3].tolist() == [17.0, 17.0]   # "stay"
    # the paper profile's view: 4 frames a crop in one 8UC4-bound canvas, the crop from (0, 0) to a neighbouring
    # cell; a diagonal is not one of its moves: rejected, naming them
    paper = core(AtariBackend.make(AtariConfig(game="boxing", fovea=30, sensory_mode="relative", relative_moves="grid",
                                               frame_history=4, start_view="upper_left"), seed=2))
    assert paper.last.rgb.shape == (84, 84, 4) and paper.env.image_encoding == "8UC4"
    with pytest.raises(InputRejected) as err:
        paper.on_twist((0.0, *option_to_twist(MOVE_NAMES.index("up-left"))), (0.0, 0.0, 0.0), now=0.0)
    assert err.value.kind == "cmd_vel_not_a_crop_move" and "up-left is not one of this view's" in str(err.value)
    paper.on_twist((0.0, *option_to_twist(MOVE_NAMES.index("down"))), (0.0, 0.0, 0.0), now=0.0)
    (down,) = paper.on_motor(np.array([1.0]), paper.last.stamp_ns, now=0.0)
    assert down.world_from_optical[:2, 3].tolist() == [0.0, 18.0] and down.sensory_action[0] == 2   # one cell down


@pytest.mark.parametrize("motor, kind", [([2.5], "motor_not_an_action"), ([18.0], "motor_not_an_action"),
                                         ([-1.0], "motor_not_an_action"), ([1.0, 2.0], "motor_wrong_length"),
                                         ([math.nan], "motor_not_finite")])
def test_atari_bad_motor_commands_are_rejected_never_clipped_into_another_action(motor, kind):
    bridge = atari_core()
    with pytest.raises(InputRejected) as err:
        bridge.on_motor(np.array(motor), bridge.last.stamp_ns, now=0.0)
    assert err.value.kind == kind and bridge.counters.rejected_motor_commands == 1
    assert bridge.last.step == 0


def test_atari_bad_sensory_commands_are_rejected_and_named():
    absolute, relative = atari_core(), atari_core("relative")
    for bridge, call, kind, message in (
            (absolute, lambda b: b.on_sensory("camera/cell", 16, 0.0), "cell_out_of_range", "outside the grid's cells 0..15"),
            (absolute, lambda b: b.on_twist((0.0, 1.0, 0.0), (0.0, 0.0, 0.0), 0.0), "cmd_vel_absolute_mode", "camera/cell"),
            (relative, lambda b: b.on_sensory("camera/cell", 3, 0.0), "cell_not_absolute_mode", "camera/cmd_vel"),
            (relative, lambda b: b.on_twist((0.5, 1.0, 0.0), (0.0, 0.0, 0.0), 0.0), "cmd_vel_not_a_crop_move", "linear.x=0.5"),
            (relative, lambda b: b.on_twist((0.0, 1.0, 0.0), (0.0, 0.0, 0.3), 0.0), "cmd_vel_not_a_crop_move", "angular"),
            (relative, lambda b: b.on_twist((0.0, math.inf, 0.0), (0.0, 0.0, 0.0), 0.0), "cmd_vel_not_finite", "NaN or inf")):
        with pytest.raises(InputRejected, match=message) as err:
            call(bridge)
        assert err.value.kind == kind
    assert absolute.counters.rejected_cmd_vel == 2 and relative.counters.rejected_cmd_vel == 4
    (after,) = relative.on_motor(np.array([0.0]), relative.last.stamp_ns, now=0.0)   # nothing rejected was applied
    assert after.world_from_optical[:2, 3].tolist() == [27.0, 27.0]


def test_a_wait_for_a_policy_that_holds_back_on_purpose_is_a_note_and_otherwise_a_warning(env):
    pending = core(env).last
    deliberate, line = waiting_note(12.3, pending, "the trainer owes 140 updates (max_due_updates 100)")
    assert deliberate and line.startswith("waiting 12 s for the motor/command answering stamp") and \
        "the policy holds it back (the trainer owes 140 updates" in line and "is the policy running" not in line
    deliberate, line = waiting_note(10.0, pending, "")
    assert not deliberate and line.endswith("is the policy running?")
