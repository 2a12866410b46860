"""SUGARL-DrQ agent: networks (factored critic, per-action heads, init, numerics), exploration and its
schedules, augmentation, TD targets by hand in every learning mode, scripted cameras, checkpoints."""
import dataclasses
import math

import numpy as np
import pytest
import torch

from hardware import needs_bf16
from sugarl_ros.core.agents.drq import (CheckpointError, SugarlAgent, load_agent, load_policy_weights, noisy_action,
                                        random_shift, std_schedule)
from sugarl_ros.core.agents.networks import GATE_AFTER, LSTMEncoder
from sugarl_ros.core.agents.sugarl import sugarl_reward, sugarl_reward_discrete
from sugarl_ros.core.scripted import raster_action
from factories import SIZE, SMALL, filled_replay
from sugarl_ros.core.config import AgentConfig, load_config
from sugarl_ros.core.pvm import PVMBuffer
from sugarl_ros.core.replay import ReplayBuffer

def obs(agent: SugarlAgent) -> np.ndarray:
    return np.random.default_rng(0).integers(0, 255, (3 * agent.cfg.frame_stack, SIZE, SIZE), dtype=np.uint8)


# --- networks ------------------------------------------------------------------------------------------
def test_motor_and_sensory_heads_are_each_an_mlp_and_single_policy_is_one_mlp_over_both():
    agent = SugarlAgent(7, SIZE, AgentConfig(**SMALL))
    motor_head, sensory_head = agent.actor.heads
    linear = lambda head: [m for m in head if isinstance(m, torch.nn.Linear)]  # noqa: E731
    assert len(linear(motor_head)) == len(linear(sensory_head)) == 3
    assert linear(motor_head)[-1].out_features == 7 and linear(sensory_head)[-1].out_features == 5
    single = SugarlAgent(7, SIZE, AgentConfig(**SMALL, single_policy=True))
    (head,) = single.actor.heads
    assert len(linear(head)) == 3 and linear(head)[-1].out_features == 12
    motor, sensory = agent.act(obs(agent))
    assert motor.shape == (7,) and sensory.shape == (5,) and np.all(np.abs(motor) <= 1) and np.all(np.abs(sensory) <= 1)


def test_critic_is_factored_q_motor_never_sees_the_sensory_action_and_vice_versa():
    agent = SugarlAgent(7, SIZE, AgentConfig(**SMALL))
    h = torch.randn(6, agent.encoder.repr_dim)
    motor, sensory = torch.rand(6, 7) * 2 - 1, torch.rand(6, 5) * 2 - 1
    base = agent.critic.heads(h, motor, sensory)
    other_sensory = agent.critic.heads(h, motor, -sensory)
    other_motor = agent.critic.heads(h, -motor, sensory)
    for i in range(2):
        assert torch.equal(base["motor"][i], other_sensory["motor"][i]), "Q^o must not depend on a^s"
        assert not torch.allclose(base["sensory"][i], other_sensory["sensory"][i])
        assert torch.equal(base["sensory"][i], other_motor["sensory"][i]), "Q^s must not depend on a^o"
        assert not torch.allclose(base["motor"][i], other_motor["motor"][i])
    (joint,) = agent.critic(h, motor, sensory)
    torch.testing.assert_close(joint[1], base["motor"][1] + base["sensory"][1])


def test_weights_are_initialised_orthogonally_with_zero_biases():
    agent = SugarlAgent(7, SIZE, AgentConfig(**SMALL))
    for module in (agent.encoder, agent.actor, agent.critic, agent.inverse):
        for m in module.modules():
            if isinstance(m, (torch.nn.Linear, torch.nn.Conv2d)):
                w = m.weight.detach().flatten(1).double()
                gain = math.sqrt(2.0) if isinstance(m, torch.nn.Conv2d) else 1.0
                gram = w @ w.T if w.shape[0] <= w.shape[1] else w.T @ w
                torch.testing.assert_close(gram, gain ** 2 * torch.eye(len(gram), dtype=torch.double), atol=1e-4, rtol=0)
                assert torch.all(m.bias == 0)


def test_lstm_modes_have_a_small_neck():
    """LSTM on the raw 39,200 conv features of an 84x84 frame: ~40.4M parameters; with the 128 neck: ~5.5M."""
    cfg = AgentConfig()
    lstm = LSTMEncoder(3, 84, cfg.lstm_neck, cfg.lstm_hidden)
    params = sum(p.numel() for p in lstm.parameters())
    assert lstm.neck[0].in_features == 39_200 and lstm.neck[0].out_features == 128
    assert params < 6e6, params


def test_bf16_runs_only_where_the_device_computes_it_natively(monkeypatch):
    import sugarl_ros.core.agents.drq as agent_module

    for native in (False, True):
        monkeypatch.setattr(agent_module, "native_bf16", lambda device, native=native: native)
        agent = SugarlAgent(7, SIZE, AgentConfig(**SMALL, bf16=True))
        encoders = [agent.encoder, *(m.encoder for m in agent.inverse.models)]
        assert agent.bf16 == native and all(e.bf16 == native for e in encoders)
    assert not SugarlAgent(7, SIZE, AgentConfig(**SMALL, bf16=False)).bf16


@needs_bf16
@pytest.mark.parametrize("scope", ["convs", "all_but_outputs"])
def test_bf16_keeps_q_values_targets_and_outputs_fp32_in_every_scope(monkeypatch, scope):
    """At |Q| ~ 60 bf16 steps by 0.25, coarser than beta * r_sugarl: every head's last layer, the Q values
    and the targets compute in fp32. `convs`: nothing but the convolutions runs in bf16 (Q equals the
    float64 critic's to 1e-4); `all_but_outputs`: the trunks and hidden layers do (Q close to it, not equal)."""
    import copy

    import sugarl_ros.core.agents.drq as agent_module

    monkeypatch.setattr(agent_module, "native_bf16", lambda device: True)   # bf16 also where it is emulated
    cfg = AgentConfig(**SMALL, bf16=True, shift_pad=0, bf16_scope=scope)
    agent = SugarlAgent(7, SIZE, cfg)
    for q in [*agent.critic.q_motor, *agent.critic.q_sensory, *agent.critic_target.q_motor, *agent.critic_target.q_sensory]:
        q[-1].bias.data.fill_(30.0)
    batch = filled_replay(cfg).gather(np.array([0, 1, 11]))
    h, later, next_h = agent.encode(batch)
    assert h.dtype == next_h.dtype == later.dtype == torch.float32
    motor, sensory = torch.as_tensor(batch.motor), torch.as_tensor(batch.sensory)
    exact = copy.deepcopy(agent.critic).double()(h.double(), motor.double(), sensory.double())
    hidden_dtypes = []
    hook = agent.critic.q_motor[0][2].register_forward_hook(lambda m, i, out: hidden_dtypes.append(out.dtype))
    for (q1, q2), (e1, e2) in zip(agent.critic(h, motor, sensory), exact):
        for q, e in ((q1, e1), (q2, e2)):
            assert q.dtype == torch.float32 and float(q.detach().abs().min()) > 50
            assert not torch.equal(q, q.to(torch.bfloat16).float()), "Q is not a bf16 value cast back"
            gap = float((q.detach().double() - e).abs().max())
            assert gap < 1e-4 if scope == "convs" else 1e-6 < gap < 0.5, gap
    hook.remove()
    assert hidden_dtypes == [torch.float32 if scope == "convs" else torch.bfloat16]
    (y,), _ = agent.targets(batch, torch.zeros(batch.rewards.shape), next_h)
    assert y.dtype == torch.float32 and not torch.equal(y, y.to(torch.bfloat16).float())
    r, loss, error = agent.intrinsic_rewards(batch, h, later)
    assert r.dtype == loss.dtype == error.dtype == torch.float32
    metrics = agent.update(filled_replay(cfg).sample(8))
    assert all(p.dtype == torch.float32 for p in agent.critic.parameters())
    assert all(s.dtype == torch.float32 for st in agent.critic_opt.state.values() for s in st.values() if s.dim())
    assert math.isfinite(metrics["critic_loss"])
    with torch.no_grad():
        full = SugarlAgent(7, SIZE, dataclasses.replace(cfg, bf16=False)).encoder
        full.load_state_dict(agent.encoder.state_dict())
        x = torch.as_tensor(batch.obs.reshape(3, 9, SIZE, SIZE))
        diff = (full(x) - agent.encoder(x)).abs().max()
    assert 0 < diff < 0.1, "the convolutions do run in bf16 (close to, not equal to, fp32)"


def test_batches_reach_a_cpu_learner_without_a_copy_and_the_cuda_path_pins_them(monkeypatch):
    """On the CPU a batch's arrays are used where they lie; on CUDA each is copied from pinned host memory
    without blocking (the copy overlaps the kernels queued before it). The CUDA branch is checked by
    recording the calls, since this machine has no GPU."""
    agent = SugarlAgent(7, SIZE, AgentConfig(**SMALL), device="cpu")
    frames = np.arange(24, dtype=np.uint8).reshape(2, 3, 4)
    on_device = agent.to_device(frames)
    assert on_device.device.type == "cpu" and np.shares_memory(on_device.numpy(), frames)
    calls = []

    class Host(torch.Tensor):
        def pin_memory(self):
            calls.append("pin_memory")
            return self

        def to(self, *args, **kwargs):
            calls.append(("to", str(args[0]), kwargs.get("non_blocking")))
            return torch.Tensor.to(self.as_subclass(torch.Tensor), "cpu")

    monkeypatch.setattr(agent, "device", torch.device("cuda"))
    monkeypatch.setattr(torch, "as_tensor", lambda x: torch.from_numpy(np.asarray(x)).as_subclass(Host))
    agent.to_device(frames)
    assert calls == ["pin_memory", ("to", "cuda", True)]


def test_encoder_folds_pixel_scaling_into_its_first_convolution_exactly():
    from sugarl_ros.core.agents.networks import Encoder

    enc = Encoder(9, 36)
    x = torch.randint(0, 256, (3, 9, 36, 36), dtype=torch.uint8)
    reference = enc.rest(enc.first(x.float() / 255.0 - 0.5)).permute(0, 2, 3, 1).flatten(1)
    torch.testing.assert_close(enc(x), reference, rtol=1e-5, atol=1e-5)
    with torch.no_grad():  # the fused conv+ReLU inference path computes the same features
        torch.testing.assert_close(enc(x), reference.detach(), rtol=1e-4, atol=1e-4)


# --- exploration, schedules, augmentation --------------------------------------------------------------
def test_std_schedule_is_linear_from_1_to_0_1_over_50k_steps():
    cfg = AgentConfig()
    assert std_schedule(0, cfg) == 1.0 and std_schedule(25_000, cfg) == pytest.approx(0.55)
    assert std_schedule(50_000, cfg) == pytest.approx(0.1) and std_schedule(10**6, cfg) == pytest.approx(0.1)


def test_acting_is_uniform_before_learning_starts_then_unclipped_gaussian_and_each_step_counts():
    agent = SugarlAgent(7, SIZE, AgentConfig(**{**SMALL, "learning_starts": 2000}))
    o = obs(agent)
    warmup = np.array([np.concatenate(agent.act(o)) for _ in range(2000)])
    assert agent.step == 2000 and agent.updates_due() == 1
    # uniform on [-1, 1]: mean 0, variance 1/3, flat histogram
    assert abs(warmup.mean()) < 0.02 and abs(warmup.var() - 1 / 3) < 0.02
    counts = np.histogram(warmup, bins=10, range=(-1, 1))[0]
    assert counts.min() > 0.8 * counts.mean()
    mean = np.concatenate(agent.act(o, explore=False))
    assert agent.step == 2000, "acting without exploration is not an agent step"
    noisy = np.array([np.concatenate(agent.act(o)) for _ in range(500)])
    deviation = np.abs(noisy - mean)
    assert (deviation > 0.3).mean() > 0.5, "the acting noise at std ~0.96 is not clipped to 0.3"
    assert np.all(np.abs(noisy) <= 1)


def test_a_still_warmup_camera_holds_while_the_arm_explores_then_the_camera_explores_too():
    agent = SugarlAgent(7, SIZE, AgentConfig(**{**SMALL, "learning_starts": 50}, warmup_camera="still"))
    o = obs(agent)
    warmup = [agent.act(o) for _ in range(50)]
    assert all(np.all(sensory == 0) for _, sensory in warmup) and np.var([m for m, _ in warmup]) > 0.2
    after = np.array([agent.act(o)[1] for _ in range(50)])
    assert after.std(0).min() > 0.3, "past the warm-up the camera explores (DrQ-v2 noise)"


def test_a_sweep_warmup_camera_turns_at_one_velocity_for_a_random_span_then_holds_each_episode():
    agent = SugarlAgent(7, SIZE, AgentConfig(**{**SMALL, "learning_starts": 400}, warmup_camera="sweep", warmup_sweep_steps=10))
    o = obs(agent)
    spans, velocities = [], []
    for _ in range(20):                                   # 20 episodes of 20 steps
        episode = np.array([agent.act(o, episode_step=t)[1] for t in range(20)])
        moving = np.any(episode != 0, axis=1)
        span = int(moving.sum())
        assert span <= 10 and not moving[span:].any(), "the turn comes first, then the camera holds still"
        if span:
            assert np.all(episode[:span] == episode[0]), "one velocity for the whole turn"
            velocities.append(episode[0])
        spans.append(span)
    assert len(set(spans)) > 4, f"the turn's length is drawn per episode: {spans}"
    assert np.abs(np.array(velocities)).max() > 0.8 and np.std(velocities) > 0.3, "velocities are uniform in [-1, 1]"
    after = np.array([agent.act(o, episode_step=t)[1] for t in range(50)])
    assert after.std(0).min() > 0.3, "past the warm-up the camera explores (DrQ-v2 noise)"


def test_updates_are_due_from_learning_starts_then_every_update_every_steps():
    agent = SugarlAgent(7, SIZE, AgentConfig(**{**SMALL, "learning_starts": 10, "update_every": 2}))
    due = []
    for _ in range(16):
        agent.act(obs(agent))
        n = agent.updates_due()
        agent.updates += n
        due.append(n)
    assert due == [0] * 9 + [1, 0, 1, 0, 1, 0, 1]


def test_clamp_passes_the_gradient_straight_through():
    mean = torch.full((1000, 1), 0.95, requires_grad=True)
    action = noisy_action(mean, 1.0, 0.3, torch.Generator().manual_seed(0))
    action.sum().backward()
    assert float((action.detach() >= 1 - 1e-5).float().mean()) > 0.3   # many samples clamped ...
    assert torch.all(mean.grad == 1.0)                                  # ... all with gradient 1
    assert float(action.detach().max()) < 1.0 and float(action.detach().min()) > -1.0


def test_random_shift_crops_a_padded_image_at_varied_offsets_shared_across_a_window():
    x = torch.arange(64 * 3 * 12 * 12, dtype=torch.float32).reshape(64, 3, 12, 12)
    y = random_shift(x, 4, torch.Generator().manual_seed(0))
    assert y.shape == x.shape and y.is_contiguous(memory_format=torch.channels_last)
    padded = torch.nn.functional.pad(x, (4, 4, 4, 4), mode="replicate")
    offsets = []
    for i in range(64):
        match = [(dy, dx) for dy in range(9) for dx in range(9) if torch.equal(padded[i, :, dy:dy + 12, dx:dx + 12], y[i])]
        assert len(match) == 1, "each sample is the padded image cropped at one offset within 4 px"
        offsets.append(match[0])
    assert len(set(offsets)) > 20, "offsets vary across the batch (not the identity)"
    window = random_shift(torch.stack([x, x + 1]), 4, torch.Generator().manual_seed(1))
    torch.testing.assert_close(window[1], window[0] + 1)      # the K observations of a sample share its shift


@pytest.mark.parametrize("inverse", ["own_encoder", "shared_features"])
def test_window_shifts_are_independent_as_drqv2_unless_the_inverse_model_needs_them_aligned(inverse):
    cfg = AgentConfig(**SMALL, inverse_input=inverse)
    replay = ReplayBuffer.for_agent(cfg, (SIZE, SIZE), 7, seed=0)
    scene = np.random.default_rng(0).integers(0, 256, (SIZE, SIZE, 3), dtype=np.uint8)
    replay.add_first(scene)                       # a still scene: every observation of the episode is equal
    for _ in range(12):
        replay.add_step(np.zeros(7), np.zeros(5), 0.0, scene, False, False)
    windows, _ = SugarlAgent(7, SIZE, cfg).training_windows(replay.gather(np.arange(2, 8).repeat(5)))
    same = [torch.equal(windows[0, i], windows[-1, i]) for i in range(windows.shape[1])]
    assert all(same) if inverse == "shared_features" else sum(same) < 0.3 * len(same)


def test_lstm_modes_augment_every_frame():
    cfg = AgentConfig(**SMALL, pvm_mode="lstm", lstm_neck=8, lstm_hidden=8)
    batch = filled_replay(cfg).gather(np.array([2, 3]))
    shifted, _ = SugarlAgent(7, SIZE, cfg).training_windows(batch)
    plain, _ = SugarlAgent(7, SIZE, AgentConfig(**{**SMALL, "shift_pad": 0}, pvm_mode="lstm")).training_windows(batch)
    assert shifted.shape == plain.shape == (2, 2, 9, SIZE, SIZE)
    frames = lambda w: w[0].reshape(2, 3, 3, SIZE, SIZE)  # noqa: E731  (sample, frame, rgb, H, W)
    for i in range(2):
        assert all(not torch.equal(frames(shifted)[i, f], frames(plain)[i, f]) for f in range(3))


# --- TD targets by hand --------------------------------------------------------------------------------
def hand_targets(agent: SugarlAgent, batch) -> list[np.ndarray]:
    """The TD targets of each critic group, computed step by step from the modules (no augmentation,
    negligible noise): stacks by slicing, r_sugarl from the inverse model, n-step sums, twin min."""
    cfg, n, b = agent.cfg, agent.cfg.n_step, agent.cfg.frame_stack
    full = np.concatenate([batch.obs[:, : b - 1], batch.seq_frames], axis=1)     # frames t-B+1 .. t+n
    stack = lambda k: torch.as_tensor(full[:, k:k + b].reshape(len(full), 3 * b, SIZE, SIZE))  # noqa: E731
    models = agent.inverse.models
    scorer = (1 - batch.fold) if len(models) == 2 else np.zeros(len(batch), int)   # the model of the other fold
    with torch.no_grad():
        feats = [agent.encoder(stack(k)) for k in range(n + 1)]
        seq = torch.as_tensor(batch.seq_frames)
        run = (lambda m, k: m(seq[:, k], seq[:, k + 1])) if cfg.inverse_input == "own_encoder" else \
            (lambda m, k: m(feats[k], feats[k + 1]))  # noqa: E731
        pred = [np.stack([run(models[j], k)[i].numpy() for i, j in enumerate(scorer)]) for k in range(n)]
        r_sugarl = np.stack([-((p - batch.seq_motor[:, k]) ** 2).mean(1) for k, p in enumerate(pred)], 1)
        if cfg.sugarl_nstep == "once":
            r_sugarl[:, 1:] = 0.0
        r_env = (batch.rewards * batch.step_mask * cfg.gamma ** np.arange(n)).sum(1)
        r_int = (agent.beta * r_sugarl * batch.step_mask * cfg.gamma ** np.arange(n)).sum(1)
        if not cfg.uses_sugarl:
            r_int = 0 * r_int
        disc = np.where(batch.bootstrap, cfg.gamma ** batch.steps, 0.0)
        h_next = torch.stack([feats[s][i] for i, s in enumerate(batch.steps)])
        motor, sensory = agent.actor(h_next)
        if cfg.sensory_policy == "fixed":
            sensory = torch.zeros_like(sensory)
        elif cfg.sensory_policy == "raster":
            sensory = torch.as_tensor(raster_action(batch.next_step_index))
        q = {k: [v.numpy() for v in vs] for k, vs in agent.critic_target.heads(h_next, motor, sensory).items()}
    if cfg.single_policy:
        return [r_env + disc * np.minimum(*q["joint"])]
    if not cfg.joint_learning:
        return [r_env + disc * np.minimum(*q["motor"]), r_int + disc * np.minimum(*q["sensory"])]
    return [r_env + r_int + disc * np.minimum(q["motor"][0] + q["sensory"][0], q["motor"][1] + q["sensory"][1])]   # min of sums


@pytest.mark.parametrize("mode", [dict(), dict(inverse_input="shared_features"), dict(joint_learning=False),
                                  dict(sugarl_reward="none"), dict(single_policy=True), dict(sensory_policy="fixed"),
                                  dict(sensory_policy="raster"), dict(sugarl_nstep="once"), dict(sugarl_heldout=False)],
                         ids=str)
def test_td_targets_equal_the_hand_computation(mode):
    cfg = AgentConfig(**SMALL, bf16=False, shift_pad=0, std_start=1e-6, std_end=1e-6, gamma=0.9, beta=0.7, **mode)
    agent = SugarlAgent(7, SIZE, cfg)
    heads = [m for m in agent.critic_target.modules()
             if isinstance(m, torch.nn.Sequential) and isinstance(m[-1], torch.nn.Linear) and m[-1].out_features == 1]
    for head, bias in zip(heads, [2.0, 3.5, 6.5, 5.0]):   # |Q'| ~ 5; Q^o_1 < Q^o_2 but Q^s_1 > Q^s_2: the
        head[-1].bias.data.fill_(bias)                    # bootstrap term and the per-head min matter
    replay = filled_replay(cfg)
    # o_0: 3 steps, bootstraps; o_3: terminal after 2 steps; o_8: truncated after 2 steps (bootstraps);
    # o_11: an episode's first observation; o_13: 2 steps deep
    batch = replay.gather(np.array([0, 3, 8, 11, 13]))
    assert list(batch.steps) == [3, 2, 2, 3, 3] and list(batch.bootstrap) == [True, False, True, True, True]
    batch.fold = np.array([0, 1, 0, 1, 1])      # both models score (the episodes' own folds may coincide)
    h, later, next_h = agent.encode(batch)
    r_sugarl = agent.intrinsic_rewards(batch, h, later)[0] if cfg.uses_sugarl else torch.zeros(batch.rewards.shape)
    got = [y.numpy() for y in agent.targets(batch, r_sugarl, next_h)[0]]
    want = hand_targets(agent, batch)
    assert len(got) == len(want) == (2 if not cfg.joint_learning and not cfg.single_policy else 1)
    for g, w in zip(got, want):
        np.testing.assert_allclose(g, w, rtol=1e-4, atol=1e-4)
    assert np.unique(np.round(got[-1], 4)).size == 5, "every sample has its own target (no batch-mean broadcast)"


def test_joint_target_takes_the_min_over_the_summed_twins_whatever_the_split_between_heads():
    """Only Q^o_i + Q^s_i is fitted, so twins agreeing on the sum may split it between their heads any
    way: here Q^o = (f, -f), Q^s = (c - f, c + f). The per-head min would give c - 2|f|."""
    agent = SugarlAgent(7, SIZE, AgentConfig(**SMALL, bf16=False))
    c, f = 1.5, 4.0
    for head, bias in zip([*agent.critic.q_motor, *agent.critic.q_sensory], [f, -f, c - f, c + f]):
        head[-1].weight.data.zero_()
        head[-1].bias.data.fill_(bias)
    h, motor, sensory = torch.randn(5, agent.encoder.repr_dim), torch.rand(5, 7), torch.rand(5, 5)
    (value,) = agent.critic.values(h, motor, sensory)
    torch.testing.assert_close(value, torch.full((5,), c))
    assert agent.critic.split_gap(agent.critic.heads(h, motor, sensory)) == pytest.approx(2 * f)
    for mode in (dict(joint_learning=False), dict(single_policy=True)):   # no joint group: no split to measure
        other = SugarlAgent(7, SIZE, AgentConfig(**SMALL, **mode))
        assert other.critic.split_gap(other.critic.heads(h, motor, sensory)) == 0.0


@pytest.mark.parametrize("inverse", ["own_encoder", "shared_features"])
def test_each_inverse_model_trains_on_its_fold_and_scores_only_the_other(inverse):
    cfg = AgentConfig(**SMALL, bf16=False, shift_pad=0, inverse_input=inverse)
    agent = SugarlAgent(7, SIZE, cfg)
    batch = filled_replay(cfg).gather(np.array([0, 1, 2, 8, 11, 12]))
    batch.fold = np.zeros(6, np.int64)                 # every transition in fold 0
    models = agent.inverse.models
    before = [[p.detach().clone() for p in m.parameters()] for m in models]
    h, later, _ = agent.encode(batch)
    r_sugarl, _ = agent.update_inverse(batch, h, later)
    changed = [any(not torch.equal(a, p) for a, p in zip(b, m.parameters())) for b, m in zip(before, models)]
    assert changed == [True, False], "only fold 0's model learns from fold 0"
    with torch.no_grad():   # ... and fold 0 is scored by model 1, which never saw it (still its old weights here)
        if inverse == "own_encoder":
            seq = torch.as_tensor(batch.seq_frames)
            predicted = models[1](seq[:, 0], seq[:, 1])
        else:
            predicted = models[1](h.detach(), later[0].detach())
    want = -((predicted - torch.as_tensor(batch.seq_motor[:, 0])) ** 2).mean(1)
    torch.testing.assert_close(r_sugarl[:, 0], want, rtol=1e-5, atol=1e-5)


def test_replay_folds_are_whole_episodes_fixed_by_their_keys():
    from sugarl_ros.core.replay import fold_of

    cfg = AgentConfig(**SMALL)
    keys = [f"actor_0/{e}" for e in range(12)]
    replay = ReplayBuffer.for_agent(cfg, (SIZE, SIZE), 7)
    frame = np.zeros((SIZE, SIZE, 3), np.uint8)
    for key in keys:
        replay.add_first(frame, key=key)
        for k in range(3):
            replay.add_step(np.zeros(7), np.zeros(5), 0.0, frame, False, k == 2)
    batch = replay.gather(replay.valid_indices())
    assert list(batch.fold) == [fold_of(keys[e]) for e in replay.episode[replay.valid_indices()]]
    assert set(batch.fold) == {0, 1} and fold_of("actor_0/3") == fold_of("actor_0/3")


def test_information_reward_is_zero_until_the_held_out_error_beats_the_blind_guess():
    cfg = AgentConfig(**SMALL, bf16=False, sugarl_reward="information")
    agent = SugarlAgent(7, SIZE, cfg)
    batch = filled_replay(cfg).gather(np.arange(6))
    h, later, _ = agent.encode(batch)
    r, _, error = agent.intrinsic_rewards(batch, h, later)
    assert not agent.inverse.informative and torch.all(r == 0)
    agent.inverse.blind_error.fill_(0.5)
    agent.inverse.informative_since.fill_(7)          # the held-out error fell below the blind guess at update 7
    r, _, error = agent.intrinsic_rewards(batch, h, later)
    torch.testing.assert_close(r[:, 0], (0.5 - error).clamp(min=0))
    assert torch.all(r >= 0) and float(r[:, 0].max()) > 0


def test_the_blind_guess_and_the_gate_follow_the_held_out_errors():
    agent = SugarlAgent(7, SIZE, AgentConfig(**SMALL))
    actions = torch.rand(64, 7) * 2 - 1                 # the blind guess (their mean) errs by ~1/3 per dimension
    for update in range(40):
        metrics = agent.inverse.track(torch.full((64,), 0.6), actions, update)
    assert float(agent.inverse.blind_error) == pytest.approx(float(actions.var(0, unbiased=False).mean()), rel=0.05)
    assert metrics["inverse_heldout_error"] == pytest.approx(0.6) and not agent.inverse.informative
    barely = 0.98 * float(actions.var(0, unbiased=False).mean())   # below the blind guess, inside the margin
    for update in range(40, 500):
        agent.inverse.track(torch.full((64,), barely), actions, update)
    assert not agent.inverse.informative, "a held-out error within informative_margin of the blind guess opens no gate"
    for update in range(500, 800):
        agent.inverse.track(torch.full((64,), 0.1), actions, update)
    assert agent.inverse.informative and 500 < int(agent.inverse.informative_since) < 800


def test_the_gate_waits_until_the_running_errors_average_many_batches():
    """A look.yaml seed opened the gate at update 1, on two one-batch estimates 5% apart by chance: even a
    far better held-out error opens it only at GATE_AFTER."""
    agent = SugarlAgent(7, SIZE, AgentConfig(**SMALL))
    actions = torch.rand(64, 7) * 2 - 1
    for update in range(GATE_AFTER):
        agent.inverse.track(torch.full((64,), 0.01), actions, update)
    assert not agent.inverse.informative
    agent.inverse.track(torch.full((64,), 0.01), actions, GATE_AFTER)
    assert int(agent.inverse.informative_since) == GATE_AFTER


def recorded_actions(module: torch.nn.Module, run, width: int) -> torch.Tensor:
    """The action columns (the last `width`) of what a Q head received while `run()` ran."""
    seen = []
    handle = module.register_forward_hook(lambda m, inputs, out: seen.append(inputs[0][:, -width:].detach().clone()))
    try:
        run()
    finally:
        handle.remove()
    return torch.cat(seen)


@pytest.mark.parametrize("where", ["target", "actor_loss"])
def test_target_policy_noise_is_clipped_at_0_3_and_follows_the_std_schedule(where):
    agent = SugarlAgent(7, SIZE, AgentConfig(**SMALL, shift_pad=0, bf16=False))
    batch = filled_replay(agent.cfg).gather(np.arange(11, 14).repeat(100))     # 300 samples
    h, later, next_h = agent.encode(batch)
    feats = next_h if where == "target" else h.detach()
    run = (lambda: agent.targets(batch, torch.zeros(batch.rewards.shape), next_h)[0]) if where == "target" else \
        (lambda: agent.actor_loss(h.detach(), batch.step_index))
    head = (agent.critic_target if where == "target" else agent.critic).q_motor[0]
    with torch.no_grad():
        mean, _ = agent.actor(feats)
    for step, std in ((0, 1.0), (agent.cfg.std_steps, 0.1)):
        agent.step = step
        deviation = (recorded_actions(head, run, 7) - mean).abs()
        inside = (mean.abs() < 0.6)                               # far from the [-1, 1] clamp
        assert float(deviation.max()) <= 0.3 + 1e-5, "the target-policy noise is clipped to std_clip"
        if std == 1.0:
            assert float((deviation[inside] > 0.3 - 1e-5).float().mean()) > 0.6, "at std 1 most samples hit the clip"
        else:
            assert abs(float(deviation[inside].pow(2).mean().sqrt()) - 0.1) < 0.02, "std 0.1 at the end of the schedule"


def test_the_diagnostic_random_motor_policy_acts_at_full_scale_on_its_dimensions_and_holds_its_action():
    cfg = AgentConfig(**SMALL, motor_policy="random", random_motor_values="sign", random_motor_hold=2,
                      random_motor_scale=[1, 1, 1, 0, 0, 0, 0.5])
    agent = SugarlAgent(7, SIZE, cfg)
    for explore in (True, False):                  # the diagnostic, also when evaluating
        actions = np.stack([agent.act(obs(agent), explore=explore, episode_step=k)[0] for k in range(40)])
        assert set(np.abs(actions[:, :3]).ravel()) == {1.0} and np.all(actions[:, 3:6] == 0)
        assert set(np.abs(actions[:, 6])) == {0.5}
        np.testing.assert_array_equal(actions[0::2], actions[1::2])   # a new action every 2 steps of the episode
        assert len({tuple(a) for a in actions[0::2]}) > 5
    with pytest.raises(ValueError, match="random_motor_scale"):
        SugarlAgent(2, SIZE, cfg)
    batch = filled_replay(cfg).gather(np.arange(6).repeat(20))
    _, _, next_h = agent.encode(batch)
    seen = recorded_actions(agent.critic_target.q_motor[0], lambda: agent.targets(batch, torch.zeros(batch.rewards.shape), next_h), 7)
    assert set(np.abs(seen[:, :3].numpy()).ravel()) == {1.0} and torch.all(seen[:, 3:6] == 0), "the TD target's motor action too"


def test_the_env_reward_weight_scales_r_env_in_the_target():
    cfg = AgentConfig(**SMALL, bf16=False, shift_pad=0, std_start=1e-6, std_end=1e-6)
    batch = filled_replay(cfg).gather(np.array([0, 3, 8]))
    full, off = SugarlAgent(7, SIZE, cfg), SugarlAgent(7, SIZE, dataclasses.replace(cfg, env_reward_weight=0.0))
    h, later, next_h = full.encode(batch)
    zeros = torch.zeros(batch.rewards.shape)
    (with_env,), m_env = full.targets(batch, zeros, next_h)
    (without,), m_off = off.targets(batch, zeros, next_h)
    r_env = (batch.rewards * batch.step_mask * cfg.gamma ** np.arange(cfg.n_step)).sum(1)
    np.testing.assert_allclose((with_env - without).numpy(), r_env, rtol=1e-5, atol=1e-5)
    assert m_off["nstep_r_env"] == 0.0 and m_env["nstep_r_env"] == pytest.approx(float(r_env.mean()), rel=1e-5)


@pytest.mark.parametrize("policy", ["fixed", "raster"])
def test_the_actor_loss_evaluates_the_scripted_camera_action(policy):
    agent = SugarlAgent(7, SIZE, AgentConfig(**SMALL, sensory_policy=policy))
    batch = filled_replay(agent.cfg).gather(np.array([0, 1, 11, 15, 16]))   # episode steps 0, 1, 0, 4, 5
    h, _, _ = agent.encode(batch)
    seen = recorded_actions(agent.critic.q_sensory[0], lambda: agent.actor_loss(h.detach(), batch.step_index), 5)
    want = np.zeros((5, 5)) if policy == "fixed" else raster_action(batch.step_index)
    np.testing.assert_array_equal(seen.numpy(), want)
    assert policy == "fixed" or len(set(map(tuple, want))) > 1


@pytest.mark.parametrize("mode", ["stack", "max", "reproject", "lstm", "reproject_lstm"])
def test_training_windows_are_the_pvm_observations_the_pvm_node_would_publish(mode):
    """Every window the trainer rebuilds from the replay equals PVMBuffer (the pvm node's code) fed the
    same frames, depths and poses one step at a time."""
    k = np.array([[20.0, 0, 9.5], [0, 20.0, 9.5], [0, 0, 1]])
    cfg = AgentConfig(**SMALL, pvm_mode=mode, shift_pad=0, inverse_input="shared_features")
    rng = np.random.default_rng(0)
    replay = ReplayBuffer.for_agent(cfg, (SIZE, SIZE), 7, seed=0)
    poses = []
    for t in range(9):                        # one episode, the camera moving 2 cm a step
        pose = np.eye(4)
        pose[:3, 3] = [0.02 * t, 0.0, 0.0]
        poses.append(pose)
        frame, depth = rng.integers(0, 256, (SIZE, SIZE, 3), dtype=np.uint8), rng.uniform(0.5, 2.0, (SIZE, SIZE))
        if t == 0:
            replay.add_first(frame, depth, pose)
        else:
            replay.add_step(np.zeros(7), np.zeros(5), 0.0, frame, False, False, depth, pose)
    agent = SugarlAgent(7, SIZE, cfg, intrinsics=k)
    t = np.array([0, 2, 5])
    windows, _ = agent.training_windows(replay.gather(t))
    for i, ti in enumerate(t):
        for j in range(cfg.n_step + 1):
            pvm = PVMBuffer(cfg.frame_stack, mode)
            for s in range(ti + j + 1):
                depth = replay.depth[s].astype(np.float32) if replay.depth is not None else None
                pvm.push(replay.frames[s].transpose(1, 2, 0), depth, poses[s])
            want = pvm.observation(k).reshape(-1, SIZE, SIZE)
            np.testing.assert_array_equal(windows[j, i].numpy(), want, err_msg=f"window {j} of t={ti}")


def test_scripted_camera_bootstraps_with_its_own_action_not_the_learned_heads():
    cfg = AgentConfig(**SMALL, bf16=False, shift_pad=0, std_start=1e-6, std_end=1e-6)
    fixed, learned = SugarlAgent(7, SIZE, dataclasses.replace(cfg, sensory_policy="fixed")), SugarlAgent(7, SIZE, cfg)
    batch = filled_replay(cfg).gather(np.array([0, 10, 13]))
    h, later, next_h = learned.encode(batch)
    zeros = torch.zeros(batch.rewards.shape)
    assert not torch.allclose(fixed.targets(batch, zeros, next_h)[0][0], learned.targets(batch, zeros, next_h)[0][0])


def test_separate_learning_each_policy_climbs_only_its_own_critic():
    def head_grads(scale_motor_q: float, scale_sensory_q: float):
        agent = SugarlAgent(7, SIZE, AgentConfig(**SMALL, joint_learning=False, bf16=False))
        for heads, scale in ((agent.critic.q_motor, scale_motor_q), (agent.critic.q_sensory, scale_sensory_q)):
            for p in heads.parameters():
                p.data.mul_(scale)
        h = torch.randn(8, agent.encoder.repr_dim, generator=torch.Generator().manual_seed(0))
        agent.actor_loss(h).backward()
        return [torch.cat([p.grad.flatten() for p in head.parameters()]) for head in agent.actor.heads]

    motor, sensory = head_grads(1.0, 1.0)
    motor_s, sensory_s = head_grads(1.0, 3.0)
    motor_o, sensory_o = head_grads(3.0, 1.0)
    assert torch.allclose(motor, motor_s) and not torch.allclose(sensory, sensory_s)
    assert torch.allclose(sensory, sensory_o) and not torch.allclose(motor, motor_o)


def test_sugarl_reward_variants():
    pred, act = torch.tensor([[0.0, 0.0], [1.0, 1.0]]), torch.zeros(2, 2)
    np.testing.assert_allclose(sugarl_reward(pred, act), [0.0, -1.0])
    np.testing.assert_allclose(sugarl_reward(pred, act, "positive"), [1.0, np.exp(-1.0)], rtol=1e-6)
    np.testing.assert_allclose(sugarl_reward(pred, act, "information", 0.5), [0.5, 0.0])   # clipped at 0
    np.testing.assert_allclose(sugarl_reward(pred, act, "information", None), [0.0, 0.0])  # gate closed
    logits = torch.log(torch.tensor([[0.7, 0.3], [0.2, 0.8]]))
    np.testing.assert_allclose(sugarl_reward_discrete(logits, torch.tensor([0, 0])), [-0.3, -0.8], rtol=1e-5)


def test_beta_is_per_agent_step_scaled_by_action_repeat():
    assert AgentConfig().beta_for("Lift", 1) == 0.3 and AgentConfig().beta_for("Lift", 2) == pytest.approx(0.6)
    assert AgentConfig().beta_for("Stack", 2) == pytest.approx(0.4) and AgentConfig(beta=0.05).beta_for("Lift", 2) == 0.05
    assert SugarlAgent(7, SIZE, AgentConfig(**SMALL), task="Lift", action_repeat=2).beta == pytest.approx(0.6)


# --- scripted camera policies --------------------------------------------------------------------------
def test_raster_sweeps_a_yaw_pitch_grid_from_the_start_view_and_restarts_each_episode():
    steps = np.arange(400)
    actions = raster_action(steps)
    assert np.all(actions[:, :3] == 0) and set(np.unique(actions[:, 3:])) <= {-1.0, 0.0, 1.0}
    pose = np.cumsum(actions[:, 3:], axis=0)                 # (yaw, pitch) in per-step units of 5 deg
    held = [tuple(pose[t]) for t in range(1, len(pose)) if np.all(actions[t] == 0) and np.all(actions[t - 1] == 0)]
    assert set(held) >= {(y, p) for y in (-4, -2, 0, 2, 4) for p in (-2, 0, 2)}, "holds at every cell of a 5x3 grid"
    period = next(t for t in range(1, 400) if np.all(pose[t] == 0) and np.array_equal(actions[t + 1:t + 30], actions[:29]))
    assert 40 < period < 150
    agent = SugarlAgent(7, SIZE, AgentConfig(**SMALL, sensory_policy="raster"))
    for k in (0, 5, 17):
        np.testing.assert_array_equal(agent.act(obs(agent), episode_step=k)[1], raster_action(k))


@pytest.mark.parametrize("policy", ["fixed", "random"])
def test_fixed_camera_holds_still_and_random_camera_is_uniform(policy):
    agent = SugarlAgent(7, SIZE, AgentConfig(**SMALL, sensory_policy=policy))
    actions = np.array([agent.act(obs(agent), episode_step=k)[1] for k in range(300)])
    if policy == "fixed":
        assert np.all(actions == 0)
    else:
        assert abs(actions.var() - 1 / 3) < 0.05 and np.all(np.abs(actions) <= 1)


# --- every switch on the same agent --------------------------------------------------------------------
@pytest.mark.parametrize("switches", [dict(), dict(inverse_input="shared_features"), dict(joint_learning=False),
                                      dict(sugarl_reward="none"), dict(sugarl_reward="positive"), dict(single_policy=True),
                                      dict(frame_stack=1), dict(pvm_mode="max"), dict(pvm_mode="lstm", lstm_hidden=16),
                                      dict(bf16=False), dict(sensory_policy="random")], ids=str)
def test_every_ablation_updates_the_same_agent(switches):
    cfg = AgentConfig(**SMALL, **switches)
    agent = SugarlAgent(7, SIZE, cfg)
    replay = filled_replay(cfg)
    modules = {name: [p.detach().clone() for p in getattr(agent, name).parameters()] for name in agent.MODULES}
    metrics = agent.update(replay.sample())
    assert np.isfinite(metrics["critic_loss"]) and np.isfinite(metrics["actor_loss"])
    # r_sugarl trains a learned camera; the single-policy and scripted-camera baselines are DrQ on r_env
    sugarl = not (switches.get("sugarl_reward") == "none" or "single_policy" in switches or "sensory_policy" in switches)
    assert ("r_sugarl" in metrics) == sugarl == cfg.uses_sugarl
    for name, before in modules.items():
        changed = any(not torch.equal(a, p) for a, p in zip(before, getattr(agent, name).parameters()))
        assert changed == (name != "inverse" or sugarl), f"{name} changed: {changed}"


@pytest.mark.parametrize("mode", ["reproject", "reproject_lstm"])
def test_reprojecting_pvm_trains_from_a_replay_with_geometry(mode):
    k = np.array([[20.0, 0, 9.5], [0, 20.0, 9.5], [0, 0, 1]])
    cfg = AgentConfig(**SMALL, pvm_mode=mode, lstm_hidden=16)
    replay = filled_replay(cfg, geometry=True)
    b = replay.sample(4)
    assert b.obs_depth.shape == (4, 3, SIZE, SIZE) and b.seq_pose.shape == (4, 4, 4, 4)
    with pytest.raises(ValueError, match="intrinsics"):   # acting needs none (the pvm node fuses); learning does
        SugarlAgent(7, SIZE, cfg).update(b)
    agent = SugarlAgent(7, SIZE, cfg, intrinsics=k)
    assert np.isfinite(agent.update(b)["critic_loss"])


def test_replay_is_built_from_the_agent_config_and_a_mismatched_batch_is_refused():
    cfg = AgentConfig(**SMALL, n_step=2, frame_stack=2)
    replay = ReplayBuffer.for_agent(cfg, (SIZE, SIZE), 7)
    assert (replay.capacity, replay.n_step, replay.frame_stack, replay.batch_size) == (200, 2, 2, 8)
    assert replay.depth is None and ReplayBuffer.for_agent(AgentConfig(pvm_mode="reproject", replay_size=50), (4, 4), 7).depth is not None
    other = filled_replay(AgentConfig(**SMALL))   # n_step 3, frame_stack 3
    with pytest.raises(ValueError, match="n_step=2"):
        SugarlAgent(7, SIZE, cfg).update(other.sample())


# --- checkpoints ---------------------------------------------------------------------------------------
def test_a_resumed_agent_continues_exactly_like_an_uninterrupted_one(tmp_path):
    cfg = AgentConfig(**{**SMALL, "learning_starts": 3}, sensory_policy="random")   # the numpy RNG matters too
    agent, replay = SugarlAgent(7, SIZE, cfg, seed=3), filled_replay(cfg)
    for _ in range(5):
        agent.act(obs(agent))
    agent.update(replay.sample())
    agent.save(tmp_path / "agent.pt", replay=replay)
    resumed_replay = filled_replay(cfg)
    resumed = load_agent(tmp_path / "agent.pt", replay=resumed_replay)
    assert (resumed.step, resumed.updates, resumed.cfg, resumed.beta) == (5, 1, cfg, agent.beta)
    for name in agent.MODULES + agent.OPTIMISERS:
        assert str(getattr(resumed, name).state_dict()) == str(getattr(agent, name).state_dict()), name
    m1 = agent.update(replay.sample())
    m2 = resumed.update(resumed_replay.sample())
    assert m1 == m2
    np.testing.assert_array_equal(np.concatenate(agent.act(obs(agent))), np.concatenate(resumed.act(obs(resumed))))
    for name in agent.MODULES:
        for a, b in zip(getattr(agent, name).parameters(), getattr(resumed, name).parameters()):
            assert torch.equal(a, b), name


def test_checkpoint_errors_name_the_file(tmp_path):
    agent = SugarlAgent(7, SIZE, AgentConfig(**SMALL))
    path = tmp_path / "agent.pt"
    agent.save(path)
    assert not list(tmp_path.glob("*.tmp-*")), "no temp file left behind"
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


def test_a_checkpoint_saved_under_the_old_format_ids_still_loads_and_its_family_is_found(tmp_path):
    """Checkpoints written before the agent moved to core/agents/drq.py say `sugarl_ros.core.agent/3` (and
    `.../acting-1`), and hold no sensory size or backend: they load as the 5-DoF camera's on robosuite."""
    from sugarl_ros.core import agents

    agent = SugarlAgent(7, SIZE, AgentConfig(**SMALL), seed=3)
    agent.step, agent.updates = 12, 4
    for kind, writer, old in (("full", agent.state_dict, "sugarl_ros.core.agent/3"), ("acting", None, "sugarl_ros.core.agent/acting-1")):
        path = tmp_path / f"{kind}.pt"
        if writer is None:
            agent.save_acting(path)
            state = torch.load(path, weights_only=True)
        else:
            state = writer()
        state["format"] = old
        for key in ("sensory_dim", "backend"):
            state.pop(key)
        torch.save(state, path)
        assert agents.family_of_checkpoint(path).name == "drq"
        fresh = SugarlAgent(7, SIZE, AgentConfig(**SMALL), seed=9)
        assert load_policy_weights(fresh, path) == 12
        assert torch.equal(fresh.actor.trunk[0].weight, agent.actor.trunk[0].weight)
    loaded = load_agent(tmp_path / "full.pt")
    assert (loaded.step, loaded.updates, loaded.sensory_dim, loaded.backend) == (12, 4, 5, "robosuite")
    with pytest.raises(CheckpointError, match="acting weights only"):
        load_agent(tmp_path / "acting.pt")


# --- config --------------------------------------------------------------------------------------------
def test_config_yaml_overrides_defaults_and_names_bad_keys(tmp_path):
    good = tmp_path / "a.yaml"
    good.write_text("lr: 0.0003\npvm_mode: max\n")
    cfg = load_config(good)
    assert cfg.lr == 3e-4 and cfg.pvm_mode == "max" and cfg.batch_size == 256
    assert (cfg.learning_starts, cfg.update_every, cfg.replay_size) == (8000, 2, 100_000)
    bad = tmp_path / "b.yaml"
    bad.write_text("learning_rate: 0.1\n")
    with pytest.raises(ValueError, match="learning_rate"):
        load_config(bad)
    for key, value in (("pvm_mode", "sideways"), ("inverse_input", "eyes"), ("update_every", 0), ("learning_starts", -1)):
        with pytest.raises(ValueError, match=key):
            load_config(**{key: value})


def test_shipped_agent_yaml_is_generated_from_the_dataclass_and_lists_exactly_the_defaults():
    from pathlib import Path

    from sugarl_ros.core.config import defaults_yaml
    from sugarl_ros.core.params import field_comments

    path = Path(__file__).resolve().parents[1] / "config" / "agent.yaml"
    assert path.read_text() == defaults_yaml(), "regenerate it: python -m sugarl_ros.core.config > config/agent.yaml"
    assert load_config(path) == AgentConfig()
    assert set(field_comments(AgentConfig)) == {f.name for f in dataclasses.fields(AgentConfig)}, "every field has a comment"
