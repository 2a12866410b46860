"""PolicyCore: one action per stamp, the step counter kept across restarts, checkpoints loaded safely."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from sugarl_ros.core.agents.drq import SugarlAgent
from sugarl_ros.core.checks import InputRejected
from sugarl_ros.core.config import AgentConfig
from factories import TINY, policy_config
from sugarl_ros.core.policy import TRAINER_QUIET, PolicyCore, trainer_hold

SMALL = AgentConfig(**TINY, learning_starts=3)


def obs(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 255, (9, 32, 32), dtype=np.uint8)


def core(tmp_path, **kw) -> PolicyCore:
    return PolicyCore(policy_config(agent=SMALL, state_file=str(tmp_path / "state.json"), **kw))


def test_train_mode_counts_steps_across_restarts_and_warms_up_uniformly(tmp_path):
    first = core(tmp_path)
    for stamp in range(5):
        first.act(stamp, obs(stamp), stamp)
    assert first.step == 5
    again = core(tmp_path)
    assert again.step == 5, "a restarted policy lost its step count"
    again.act(10, obs(10), 0)
    assert again.agent.step == 6 and again.step == 6     # past learning_starts: the agent acts on its std schedule
    with pytest.raises(ValueError, match="already answered"):
        again.act(10, obs(10), 0)
    ev = core(tmp_path, mode="eval")
    m1, s1, _ = ev.act(20, obs(1), 0)
    m2, s2, _ = ev.act(21, obs(1), 0)
    assert ev.step == 6 and np.array_equal(m1, m2) and np.array_equal(s1, s2), "eval takes the means and counts nothing"


def test_a_damaged_state_file_names_itself(tmp_path):
    (tmp_path / "state.json").write_text("{not json")
    with pytest.raises(ValueError, match="state.json"):
        core(tmp_path)


def test_checkpoints_load_before_the_next_action_and_a_bad_one_keeps_the_old_weights(tmp_path):
    policy = core(tmp_path, mode="eval", seed=5)
    before = policy.act(0, obs(0), 0)[0]
    trained = SugarlAgent(7, 32, SMALL, seed=9)
    trained.step = 1234
    trained.save(tmp_path / "good.pt")
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    SugarlAgent(7, 32, AgentConfig(feature_dim=16, hidden_dim=32, pvm_mode="max", bf16=False)).save(tmp_path / "other.pt")
    for stamp, name, reason in ((1, "bad.pt", "damaged"), (2, "other.pt", "pvm_mode")):
        policy.announce(str(tmp_path / name))
        motor, _, log = policy.act(stamp, obs(0), 0)
        assert np.array_equal(motor, before), f"{name} changed the weights"
        if stamp == 1:   # the first of the kind is said, the next only counted
            assert "the previous weights act on" in log[0] and name in log[0] and reason in log[0], log
        else:
            assert log == [] and policy.rejections.reasons == {"checkpoint_unloadable": 2}
    policy.announce(str(tmp_path / "good.pt"))
    motor, _, log = policy.act(9000, obs(0), 0)
    assert np.allclose(motor, trained.act(obs(0), explore=False)[0]) and "good.pt" in log[0]
    assert policy.checkpoint_step == 1234


def test_a_rewritten_checkpoint_file_is_reloaded_when_watched(tmp_path):
    path = tmp_path / "ckpt.pt"
    SugarlAgent(7, 32, SMALL, seed=1).save(path)
    policy = core(tmp_path, mode="eval", checkpoint=str(path))
    first = policy.act(0, obs(0), 0)[0]
    assert not policy.checkpoint_changed()
    newer = SugarlAgent(7, 32, SMALL, seed=2)
    newer.save(path)
    assert policy.checkpoint_changed()
    motor, _, log = policy.act(1, obs(0), 0)
    assert not np.allclose(motor, first) and np.allclose(motor, newer.act(obs(0), explore=False)[0]) and log


def test_the_trainers_schedule_holds_the_policy_only_while_it_owes_updates_or_has_not_been_heard():
    """max_due_updates 0 alternates strictly; a trainer not heard yet holds the policy from learning_starts
    on (so one that starts slowly is not outrun), a trainer gone quiet for TRAINER_QUIET s holds nobody."""
    cfg = policy_config(agent=AgentConfig(learning_starts=40), max_due_updates=0)
    assert trainer_hold(cfg, 39, 0, None, 100.0) == "", "no update is due before learning_starts"
    assert "nothing heard" in trainer_hold(cfg, 40, 0, None, 100.0)
    assert "owes 3" in trainer_hold(cfg, 50, 3, 99.0, 100.0)
    assert trainer_hold(cfg, 50, 0, 99.0, 100.0) == "", "nothing owed"
    assert trainer_hold(cfg, 50, 3, 100.0 - TRAINER_QUIET - 0.1, 100.0) == "", "a quiet trainer holds nobody back"
    assert trainer_hold(replace(cfg, max_due_updates=5), 50, 5, 99.0, 100.0) == ""
    assert trainer_hold(replace(cfg, max_due_updates=-1), 500, 10**6, None, 100.0) == "", "-1: never waits"


def test_an_announced_checkpoint_outside_the_runs_folder_is_refused(tmp_path):
    (tmp_path / "run").mkdir()
    policy = core(tmp_path, mode="eval", checkpoint=str(tmp_path / "run" / "acting.pt"))
    policy.announce(str(tmp_path / "run" / "agent.pt"))
    assert policy.pending_checkpoint == str(tmp_path / "run" / "agent.pt")
    for elsewhere in (tmp_path / "other" / "agent.pt", tmp_path / "run" / ".." / "agent.pt", "/etc/passwd"):
        with pytest.raises(InputRejected, match="not in .*run") as err:
            policy.announce(str(elsewhere))
        assert err.value.kind == "checkpoint_outside_run"
    assert core(tmp_path / "anywhere").announce_dir == ""   # no checkpoint and no announce_from: any


def test_deploy_mode_loads_and_checks_its_checkpoint_at_start_and_scales_the_twist_to_its_rate(tmp_path):
    """A deployed policy acts greedily (or with deploy_noise) with a checkpoint loaded before the first image;
    one of another family, image size or PVM is refused with the reason; rates are per step of 1/rate_hz."""
    import math

    from sugarl_ros.core.agents.dqn import SugarlDqnAgent
    from sugarl_ros.core.backends.robosuite import EnvConfig
    from sugarl_ros.core.checkpoints import CheckpointError
    from sugarl_ros.core.config import DqnConfig
    from sugarl_ros.core.fovea import FoveaGrid

    trained = SugarlAgent(7, 32, SMALL, seed=9)
    trained.step = 500
    trained.save(tmp_path / "look.pt")
    env = EnvConfig(image_width=32, image_height=32)
    policy = core(tmp_path, mode="deploy", checkpoint=str(tmp_path / "look.pt"), rate_hz=5.0, env=env)
    assert "32x32" in policy.deploy() and policy.checkpoint_step == 500
    first, again = policy.act(1, obs(1), 0), policy.act(2, obs(1), 0)
    assert np.array_equal(first[0], again[0]) and np.array_equal(first[1], again[1]) and policy.step == 0
    assert not first[2], "loaded at start: nothing left to load at the first action"
    topic, (linear, angular) = policy.cfg.sensory_command(np.array([0.0, 0.0, 0.0, 1.0, -1.0]))
    assert topic == "camera/cmd_vel" and angular[2] == pytest.approx(math.radians(5) / 0.2)   # 5 deg a step of 1/5 s
    assert angular[1] == pytest.approx(-math.radians(5) / 0.2) and linear == (0.0, 0.0, 0.0)
    noisy = core(tmp_path, mode="deploy", checkpoint=str(tmp_path / "look.pt"), rate_hz=5.0, env=env, deploy_noise=0.3)
    noisy.deploy()
    a, b = noisy.act(1, obs(1), 0), noisy.act(2, obs(1), 0)
    assert not np.array_equal(a[1], b[1]) and np.all(np.abs(a[1]) <= 1)
    SugarlDqnAgent(3, FoveaGrid(36, 18, "absolute", cells=2), 1, DqnConfig(learning_starts=0, frame_stack=2, replay_size=100),
                   "toy", seed=0).save(tmp_path / "atari.pt")
    for why, checkpoint, kw in (
            ("is a SUGARL-DQN agent", "atari.pt", {}),
            ("image 32x32, the camera adapter sends 84x84", "look.pt", {"env": EnvConfig()}),
            ("pvm_mode 'stack', the pvm node runs 'max'", "look.pt", {"agent": replace(SMALL, pvm_mode="max")}),
            ("needs an existing checkpoint", "missing.pt", {})):
        refused = PolicyCore(policy_config(**{"agent": SMALL, "mode": "deploy", "checkpoint": str(tmp_path / checkpoint),
                                              "env": env, **kw}))
        with pytest.raises(CheckpointError, match=why):
            refused.deploy()
        assert refused.agent is None
