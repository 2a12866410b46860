"""SUGARL-DrQ agent: shapes and ranges, schedules, augmentation, per-sample r_sugarl targets, ablations, checkpoints."""
import numpy as np
import pytest
import torch

from sugarl_ros.agent import (CheckpointError, SugarlAgent, load_agent, random_shift, std_schedule, sugarl_reward,
                              sugarl_reward_discrete)
from sugarl_ros.config import AgentConfig, load_config
from sugarl_ros.replay import Batch

SMALL = dict(hidden_dim=32, feature_dim=16, batch_size=4)


def batch(n=2, size=36, steps=3, terminal=False, seed=0) -> Batch:
    rng = np.random.default_rng(seed)
    frames = lambda *s: rng.integers(0, 256, s, dtype=np.uint8)  # noqa: E731
    mask = np.ones((n, steps), np.float32)
    if terminal:
        mask[:, 1:] = 0
    return Batch(obs=frames(n, 3, 3, size, size), next_obs=frames(n, 3, 3, size, size),
                 motor=rng.uniform(-1, 1, (n, 7)).astype(np.float32), sensory=rng.uniform(-1, 1, (n, 5)).astype(np.float32),
                 rewards=rng.normal(size=(n, steps)).astype(np.float32), step_mask=mask,
                 seq_frames=frames(n, steps + 1, 3, size, size), seq_motor=rng.uniform(-1, 1, (n, steps, 7)).astype(np.float32),
                 discount=np.zeros(n, np.float32) if terminal else np.full(n, 0.99 ** steps, np.float32))


def test_actor_outputs_bounded_motor_and_sensory_actions():
    agent = SugarlAgent(7, 36, AgentConfig(**SMALL))
    motor, sensory = agent.act(np.random.randint(0, 255, (9, 36, 36), dtype=np.uint8))
    assert motor.shape == (7,) and sensory.shape == (5,)
    assert np.all(np.abs(motor) <= 1) and np.all(np.abs(sensory) <= 1)
    h = agent.encoder(torch.zeros(4, 9, 36, 36))
    assert len(agent.critic(h, torch.zeros(4, 7), torch.zeros(4, 5))) == 4  # twin Q^o, twin Q^s


def test_std_schedule_is_linear_from_1_to_0_1_over_50k_steps():
    cfg = AgentConfig()
    assert std_schedule(0, cfg) == 1.0 and std_schedule(25_000, cfg) == pytest.approx(0.55)
    assert std_schedule(50_000, cfg) == pytest.approx(0.1) and std_schedule(10**6, cfg) == pytest.approx(0.1)


def test_random_shift_keeps_shape_and_moves_at_most_4_pixels():
    x = torch.arange(2 * 3 * 20 * 20, dtype=torch.float32).reshape(2, 3, 20, 20)
    y = random_shift(x, 4)
    assert y.shape == x.shape
    padded = torch.nn.functional.pad(x, (4, 4, 4, 4), mode="replicate")
    for i in range(2):
        matches = [(dy, dx) for dy in range(9) for dx in range(9) if torch.equal(padded[i, :, dy:dy + 20, dx:dx + 20], y[i])]
        assert matches, "each sample is the padded image cropped at an offset within 4 px"


def test_each_sample_regresses_to_its_own_sugarl_reward_not_the_batch_mean():
    agent = SugarlAgent(7, 36, AgentConfig(**SMALL, beta=0.3))
    b = batch(terminal=True)  # one step, no bootstrap: y = r + beta * r_sugarl
    r_sugarl, _ = agent.intrinsic_rewards(b)
    (y,) = agent.targets(b, r_sugarl, agent._prep(torch.as_tensor(b.next_obs).reshape(2, 9, 36, 36)))
    with torch.no_grad(), agent._autocast():
        pred = agent.inverse(agent._prep(torch.as_tensor(b.seq_frames[:, 0])), agent._prep(torch.as_tensor(b.seq_frames[:, 1])))
    mse = ((pred.float().numpy() - b.seq_motor[:, 0]) ** 2).mean(axis=1)
    hand = b.rewards[:, 0] - 0.3 * mse
    assert y.shape == (2,), "targets are per sample (no (B,1)+(B,) broadcast to (B,B))"
    np.testing.assert_allclose(y.numpy(), hand, rtol=1e-4, atol=1e-5)
    assert abs(mse[0] - mse[1]) > 1e-4 and abs(y[0] - y[1]) > 1e-4


def test_sugarl_reward_variants():
    pred, act = torch.tensor([[0.0, 0.0], [1.0, 1.0]]), torch.zeros(2, 2)
    np.testing.assert_allclose(sugarl_reward(pred, act), [0.0, -1.0])
    np.testing.assert_allclose(sugarl_reward(pred, act, "positive"), [1.0, np.exp(-1.0)], rtol=1e-6)
    logits = torch.log(torch.tensor([[0.7, 0.3], [0.2, 0.8]]))
    np.testing.assert_allclose(sugarl_reward_discrete(logits, torch.tensor([0, 0])), [-0.3, -0.8], rtol=1e-5)


@pytest.mark.parametrize("switches", [dict(), dict(joint_learning=False), dict(sugarl_reward="none"),
                                      dict(sugarl_reward="positive"), dict(single_policy=True), dict(frame_stack=1),
                                      dict(pvm_mode="max"), dict(pvm_mode="lstm", lstm_hidden=16), dict(bf16=False)])
def test_every_ablation_updates_the_same_agent(switches):
    cfg = AgentConfig(**SMALL, **switches)
    agent = SugarlAgent(7, 36, cfg)
    b = batch(seed=1)
    if cfg.frame_stack == 1:
        b.obs, b.next_obs = b.obs[:, -1:], b.next_obs[:, -1:]
    before = [p.detach().clone() for p in agent.critic.parameters()]
    metrics = agent.update(b)
    assert np.isfinite(metrics["critic_loss"]) and np.isfinite(metrics["actor_loss"])
    assert ("r_sugarl" in metrics) == cfg.uses_sugarl
    assert any(not torch.equal(a, p) for a, p in zip(before, agent.critic.parameters()))


@pytest.mark.parametrize("policy", ["fixed", "random", "raster"])
def test_scripted_camera_policies_pair_with_the_motor_policy(policy):
    agent = SugarlAgent(7, 36, AgentConfig(**SMALL, sensory_policy=policy))
    obs = np.zeros((9, 36, 36), np.uint8)
    actions = np.array([agent.act(obs)[1] for _ in range(45)])
    if policy == "fixed":
        assert np.all(actions == 0)
    elif policy == "raster":
        assert set(actions[:, 3]) == {1.0, -1.0} and np.all(actions[:, :3] == 0)
    else:
        assert actions.std() > 0.3


def test_checkpoint_round_trip_and_clear_errors(tmp_path):
    agent = SugarlAgent(7, 36, AgentConfig(**SMALL))
    agent.update(batch())
    agent.step = 1234
    path = tmp_path / "agent.pt"
    agent.save(path)
    loaded = load_agent(path)
    assert loaded.step == 1234 and loaded.updates == 1 and loaded.cfg == agent.cfg
    obs = np.random.randint(0, 255, (9, 36, 36), dtype=np.uint8)
    np.testing.assert_array_equal(loaded.act(obs, explore=False)[0], agent.act(obs, explore=False)[0])
    assert loaded.critic_opt.state_dict()["state"], "optimiser state is restored"
    damaged = tmp_path / "damaged.pt"
    damaged.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(CheckpointError, match="damaged.pt"):
        load_agent(damaged)
    with pytest.raises(CheckpointError, match="no such file"):
        load_agent(tmp_path / "missing.pt")
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(3)}, other)
    with pytest.raises(CheckpointError, match="not a sugarl_ros"):
        load_agent(other)


def test_config_yaml_overrides_defaults_and_names_bad_keys(tmp_path):
    good = tmp_path / "a.yaml"
    good.write_text("lr: 0.0003\npvm_mode: max\n")
    cfg = load_config(good)
    assert cfg.lr == 3e-4 and cfg.pvm_mode == "max" and cfg.batch_size == 256
    assert AgentConfig().beta_for("Lift") == 0.3 and AgentConfig().beta_for("Stack") == 0.2
    bad = tmp_path / "b.yaml"
    bad.write_text("learning_rate: 0.1\n")
    with pytest.raises(ValueError, match="learning_rate"):
        load_config(bad)
    with pytest.raises(ValueError, match="pvm_mode"):
        load_config(pvm_mode="sideways")


@pytest.mark.parametrize("mode", ["reproject", "reproject_lstm"])
def test_reprojecting_pvm_trains_from_a_replay_with_geometry(mode):
    from sugarl_ros.replay import ReplayBuffer

    rng = np.random.default_rng(0)
    k = np.array([[40.0, 0, 17.5], [0, 40.0, 17.5], [0, 0, 1]])
    rb = ReplayBuffer(64, (36, 36), motor_dim=7, store_geometry=True, seed=0)
    pose = np.eye(4)
    rb.add_first(rng.integers(0, 255, (36, 36, 3), dtype=np.uint8), np.ones((36, 36)), pose)
    for t in range(20):
        pose = pose.copy()
        pose[0, 3] += 0.01
        rb.add_step(rng.uniform(-1, 1, 7), rng.uniform(-1, 1, 5), 1.0, rng.integers(0, 255, (36, 36, 3), dtype=np.uint8),
                    False, False, np.ones((36, 36)), pose)
    b = rb.sample(4)
    assert b.obs_depth.shape == (4, 3, 36, 36) and b.obs_pose.shape == (4, 3, 4, 4)
    with pytest.raises(ValueError, match="intrinsics"):
        SugarlAgent(7, 36, AgentConfig(**SMALL, pvm_mode=mode, lstm_hidden=16))
    agent = SugarlAgent(7, 36, AgentConfig(**SMALL, pvm_mode=mode, lstm_hidden=16), intrinsics=k)
    obs, _ = agent.observations(b)
    assert obs.shape == ((4, 9, 36, 36) if mode == "reproject" else (4, 3, 3, 36, 36))
    assert np.isfinite(agent.update(b)["critic_loss"])


def test_encoder_folds_pixel_scaling_into_its_first_convolution_exactly():
    from sugarl_ros.agent import Encoder

    enc = Encoder(9, 36)
    x = torch.randint(0, 256, (3, 9, 36, 36), dtype=torch.uint8)
    reference = enc.rest(enc.first(x.float() / 255.0 - 0.5)).permute(0, 2, 3, 1).flatten(1)
    torch.testing.assert_close(enc(x), reference, rtol=1e-5, atol=1e-5)
    with torch.no_grad():  # the fused conv+ReLU inference path computes the same features
        torch.testing.assert_close(enc(x), reference.detach(), rtol=1e-4, atol=1e-4)


def test_shipped_agent_yaml_lists_exactly_the_defaults():
    from pathlib import Path

    assert load_config(Path(__file__).resolve().parents[1] / "config" / "agent.yaml") == AgentConfig()


@pytest.mark.parametrize("joint", [True, False])
def test_motor_head_follows_q_sensory_only_with_joint_learning(joint):
    def motor_head_grad(scale_qs):
        torch.manual_seed(0)
        agent = SugarlAgent(7, 36, AgentConfig(**SMALL, joint_learning=joint, bf16=False))
        for head in agent.critic.q[2:]:            # the Q^s heads
            for p in head.parameters():
                p.data.mul_(scale_qs)
        h = agent.encoder(torch.as_tensor(batch().obs).reshape(2, 9, 36, 36)).detach()
        torch.manual_seed(1)
        agent.actor_loss(h).backward()
        return agent.actor.heads[0].weight.grad.clone()

    same = torch.allclose(motor_head_grad(1.0), motor_head_grad(3.0))
    assert same != joint, "joint learning couples the motor head to Q^s; separate learning does not"
