"""SUGARL-DQN without ROS: its TD target by hand, epsilon-greedy per head, checkpoints, the schedule of Q
and its target, and what it learns on the FovealMotion toy (pooled over seeds)."""
from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from factories import TINY, filled_option_replay, keys_of_each_fold
from hardware import needs_bf16
from sugarl_ros.core.agents.dqn import SugarlDqnAgent, epsilon, load_dqn
from sugarl_ros.core.agents.drq import CheckpointError, SugarlAgent
from sugarl_ros.core.config import AgentConfig, DqnConfig
from sugarl_ros.core.fovea import FoveaGrid
from sugarl_ros.core.pvm import fuse
from sugarl_ros.core.replay import fold_of
from toy_runs import TOYS, pooled
from toy_tasks import FovealMotion


# --- SUGARL-DQN -------------------------------------------------------------------------------------------
def small_agent(**cfg) -> SugarlDqnAgent:
    defaults = dict(learning_starts=0, frame_stack=2, beta=0.5, gamma=0.9, replay_size=100)
    return SugarlDqnAgent(3, FoveaGrid(36, 18, "absolute", cells=2), 1, DqnConfig(**{**defaults, **cfg}), "toy", seed=0)


def test_the_target_is_r_env_plus_beta_held_out_r_sugarl_plus_gamma_max_q_motor_plus_max_q_sensory():
    agent = small_agent()
    replay = filled_option_replay(agent)
    batch = replay.gather(replay.valid_indices())
    assert set(batch.fold.tolist()) == {0, 1}
    frames = torch.from_numpy(batch.obs)
    later = torch.from_numpy(batch.next_obs)
    obs, next_obs = fuse(frames, "stack").float() / 255, fuse(later, "stack").float() / 255
    motor = torch.as_tensor(batch.motor[:, 0]).long()
    with torch.no_grad():   # by hand, before the update moves anything: each sample scored by the other fold's model
        p = torch.stack([F.softmax(agent.inverse[1 - f](obs[i:i + 1], next_obs[i:i + 1]), dim=1)[0, motor[i]]
                         for i, f in enumerate(batch.fold)])
        r_by_hand = -(1 - p)
        q_motor, q_sensory = agent.q_target(next_obs)
        future = q_motor.max(1).values + q_sensory.max(1).values
        boot = torch.as_tensor(batch.bootstrap).float()
        reward = torch.sign(torch.as_tensor(batch.rewards[:, 0]))   # DQN's clip
        target_by_hand = reward + 0.5 * r_by_hand + 0.9 * boot * future
    # the terminal step does not bootstrap, the time limit does (and every other step does)
    last_of = {int(batch.fold[i]): bool(batch.bootstrap[i]) for i in range(len(batch))
               if batch.next_step_index[i] == 6}
    assert last_of == {fold_of(keys_of_each_fold()[0]): False, fold_of(keys_of_each_fold()[1]): True}
    assert batch.bootstrap.sum() == len(batch) - 1
    x, nx, m, _ = agent.inputs(batch)
    r, metrics = agent.update_inverse(batch, x, nx, m)
    assert torch.allclose(r, r_by_hand, atol=1e-6)
    assert metrics["inverse_heldout_error"] == pytest.approx(float(1 - p.mean()), abs=1e-6)
    assert torch.allclose(agent.target(batch, r, nx), target_by_hand, atol=1e-5)
    # the learning-to-look diagnostic: r_env weighted out of the target, the game action random also when greedy
    look = small_agent(motor_policy="random", env_reward_weight=0.0)
    look.q_target.load_state_dict(agent.q_target.state_dict())
    assert torch.allclose(look.target(batch, r, nx), 0.5 * r_by_hand + 0.9 * boot * future, atol=1e-5)
    observation = np.zeros((2, 36, 36), np.uint8)
    assert len({look.act(observation, explore=False)[0] for _ in range(40)}) == 3
    assert len({agent.act(observation, explore=False)[0] for _ in range(40)}) == 1
    # information: max(0, p - the blind guess's frequency of the action), from the same held-out models
    informed = small_agent(sugarl_reward="information")
    informed.action_freq = torch.tensor([0.6, 0.3, 0.1])   # the blind guess's frequencies, before this batch moves them
    freq = informed.action_freq[motor].clone()
    r_info, _ = informed.update_inverse(batch, x, nx, m)
    assert torch.allclose(r_info, (p - freq).clamp(min=0), atol=1e-6) and (r_info >= 0).all() and (r_info > 0).any()
    # in-sample (the paper's): one model scores every sample with its own logits from before its step
    single = small_agent(sugarl_heldout=False)
    assert len(single.inverse) == 1
    with torch.no_grad():
        p_own = F.softmax(single.inverse[0](x, nx), dim=1).gather(1, m[:, None])[:, 0]
    before = [w.clone() for w in single.inverse.parameters()]
    r_own, own_metrics = single.update_inverse(batch, x, nx, m)
    assert torch.allclose(r_own, -(1 - p_own), atol=1e-6)
    assert own_metrics["inverse_own_error"] == pytest.approx(float(1 - p_own.mean()), abs=1e-6)
    assert any(not torch.equal(w, b) for w, b in zip(single.inverse.parameters(), before))   # and it stepped
    # the loss fits Q^o(a^o) + Q^s(a^s) to it
    sensory = torch.as_tensor(batch.sensory[:, 0]).long()
    qo, qs = agent.q(x)
    assert torch.allclose(agent.q_values(x, m, sensory), qo.gather(1, m[:, None])[:, 0] + qs.gather(1, sensory[:, None])[:, 0])

    # a step that took no sensory option (STAY) fits Q^o alone
    stay = sensory.clone()
    stay[0] = -1
    assert torch.allclose(agent.q_values(x, m, stay)[:1], qo.gather(1, m[:1, None])[:, 0])
    # a scripted view: DQN on the env reward, Q^o alone
    scripted = small_agent(sensory_policy="raster")
    with torch.no_grad():
        expected = reward + 0.9 * boot * scripted.q_target(next_obs)[0].max(1).values
    assert torch.allclose(scripted.target(batch, torch.ones(len(batch)), nx), expected, atol=1e-5)
    # single policy: one head over the (motor, sensory) pairs
    single = small_agent(single_policy=True)
    with torch.no_grad():
        joint = single.q_target(next_obs)[0]
    assert joint.shape == (len(batch), 12)
    expected = reward + 0.9 * boot * joint.max(1).values
    assert torch.allclose(single.target(batch, torch.ones(len(batch)), nx), expected, atol=1e-5)
    qj = single.q(x)[0]
    assert torch.allclose(single.q_values(x, m, sensory), qj.gather(1, (m * 4 + sensory)[:, None])[:, 0])


def test_epsilon_greedy_per_head_follows_the_papers_schedule_and_a_checkpoint_resumes_exactly(tmp_path):
    cfg = DqnConfig()
    assert (epsilon(0, cfg), epsilon(50_000, cfg), epsilon(100_000, cfg), epsilon(400_000, cfg)) == \
        pytest.approx((1.0, 0.505, 0.01, 0.01))
    agent = small_agent(eps_start=0.5, eps_end=0.5)
    replay = filled_option_replay(agent)
    for _ in range(3):
        agent.update(replay.sample())
    obs = np.random.default_rng(1).integers(0, 256, (2, 36, 36), dtype=np.uint8)
    greedy = agent.act(obs, explore=False)
    explored = np.array([agent.act(obs) for _ in range(600)]) != np.array(greedy)
    # each head its own coin: exactly one head off its greedy choice in 1/3 x 5/8 + 2/3 x 3/8 = 11/24 of the
    # steps (3 motor actions, 4 sensory options, epsilon 0.5); with one coin for both only in 5/24
    assert 0.38 < (explored.sum(axis=1) == 1).mean() < 0.54, (explored.sum(axis=1) == 1).mean()
    agent.save(tmp_path / "dqn.pt")
    again = load_dqn(tmp_path / "dqn.pt")
    assert (again.step, again.updates) == (agent.step, agent.updates) == (600, 3)
    assert [again.act(obs) for _ in range(30)] == [agent.act(obs) for _ in range(30)]   # weights and exploration RNG
    batch = replay.sample()
    assert again.update(batch) == pytest.approx(agent.update(batch))
    (tmp_path / "half.pt").write_bytes((tmp_path / "dqn.pt").read_bytes()[:5000])
    with pytest.raises(CheckpointError, match="half.pt is damaged"):
        load_dqn(tmp_path / "half.pt")
    SugarlAgent(7, 36, AgentConfig(**TINY)).save(tmp_path / "drq.pt")
    with pytest.raises(CheckpointError, match=r"drq.pt is not a sugarl_ros.core.agents.dqn/1 checkpoint"):
        load_dqn(tmp_path / "drq.pt")


@pytest.mark.slow
@pytest.mark.parametrize("bf16", [False, pytest.param(True, marks=needs_bf16)], ids=["fp32", "bf16 convs"])
def test_sugarl_dqn_learns_to_look_where_the_motor_action_shows_from_r_sugarl_alone(bf16):
    """FovealMotion: env reward 0, only cell 3 shows what the motor did. SUGARL-DQN's greedy sensory head
    looks there in 1,000 steps, and the view it learned tells the held-out model the action; without
    r_sugarl the head is arbitrary (0.05, one seed), with r_sugarl's sign flipped or Q^s left out of the
    fitted value it never looks there (0.0). Learning is the same in both precision modes."""
    precision = {"bf16": bf16, "bf16_scope": "convs"} if bf16 else {"bf16": False}
    mean, runs = pooled("dqn_look", precision)
    print(f"dqn toy per seed: {runs}")
    # measured (fp32, bench/toys.py, the difference input) per seed 0..7, share of greedy steps at cell 3: 1.0 on
    # each (the pair input: 1.0 1.0 0.9 1.0 1.0 1.0 1.0 1.0; its held-out error over blind on seeds 0..4: 0.40-0.51)
    assert mean > TOYS["dqn_look"].margin, runs
    assert np.mean([r["heldout_over_blind"] for r in runs]) < 0.7, runs


@pytest.mark.slow
def test_the_information_reward_plays_on_where_quitting_ends_the_episode_and_still_learns_to_look():
    """FovealMotion with a quit action (motor action 2 ends the episode, as a lost life ends one in Atari;
    env reward 0). The information reward max(0, p - f(a)) is never negative: the greedy agent plays the
    whole episode and still looks at the cell that shows the motor action. (The paper's -(1 - p) is never
    positive, so a shorter episode collects less of it; whether the greedy agent learns to quit depends on
    the seed: mean game lengths 15.4, 7.6, 20.7, 25.0 and 1.4 of 25 on seeds 0..4, so it is measured by
    bench/toys.py, not asserted.)"""
    _, runs = pooled("quit", {"bf16": False})
    print(f"quit toy, information reward, per seed: {runs}")
    # measured: length 25.0 on every seed 0..7 (bench/toys.py, with the pair input and the difference), look 1.0 on every seed 0..4
    assert np.mean([r["length"] for r in runs]) >= TOYS["quit"].margin * FovealMotion.horizon, runs
    assert np.mean([r["look"] for r in runs]) >= 0.9, runs


@pytest.mark.slow
def test_the_paper_pvm_shows_the_motion_inside_the_crop_that_a_pvm_of_canvases_never_shows():
    """SpriteInCell: a raster crop visits the sprite's cell every 4th step; the action shows only in the
    sprite's motion between two frames in a row. Through the paper profile's PVM (4 frames a crop, max over
    3 steps) the inverse model reads the action where the crop holds the sprite; through ours (a frame a
    crop, 4 canvases side by side: the cell last seen 4 steps before, the sprite since moved on) it does no
    better than the blind guess. Elsewhere neither can."""
    from toy_runs import in_processes, run_toy

    runs = in_processes(run_toy, [(name, seed, {"bf16": False}) for name in ("pvm_paper", "pvm_ours") for seed in TOYS[name].seeds])
    paper, ours = runs[:len(TOYS["pvm_paper"].seeds)], runs[len(TOYS["pvm_paper"].seeds):]
    print(f"inverse error over blind (paper PVM, ours) per seed: {paper} {ours}")
    # measured (bench/toys.py, fp32, AMD EPYC AVX2) per seed 0..7, 1 - error/blind with the paper's PVM:
    # 0.991 0.977 0.857 0.938 0.987 0.991 0.973 0.971 (mean 0.961, sd 0.045); error/blind with ours:
    # 1.002 0.992 1.007 1.010 1.000 1.014 1.004 0.994 (mean 1.003, sd 0.008): one seed each is 10 sds clear
    assert np.mean([TOYS["pvm_paper"].value(r) for r in paper]) > TOYS["pvm_paper"].margin, paper
    assert np.mean([TOYS["pvm_ours"].value(r) for r in ours]) > TOYS["pvm_ours"].margin, ours
    assert all(r["elsewhere"] > 0.9 for r in paper + ours), "where the crop does not hold the sprite, nothing shows"


def test_the_inverse_models_read_the_motion_beside_the_new_view_or_the_pair_as_the_profile_says():
    """`inverse_frames: difference` (ours) feeds the inverse models' stem (o_t+1 - o_t, o_t+1); pair (the paper
    profile's) feeds it (o_t, o_t+1): with the same weights, each gives the other's logits on those inputs."""
    from sugarl_ros.core.backends.atari import profile

    assert DqnConfig().inverse_frames == "difference" and profile("paper")[1]["inverse_frames"] == "pair"
    ours, paper = small_agent(), small_agent(inverse_frames="pair")
    paper.inverse.load_state_dict(ours.inverse.state_dict())
    o, o2 = torch.rand(2, 4, 2, 36, 36)   # (N, frame_stack, 36, 36): 2 stacked canvases an observation
    with torch.no_grad():
        torch.testing.assert_close(ours.inverse[0](o, o2), paper.inverse[0](o2 - o, o2))
        assert not torch.allclose(ours.inverse[0](o, o2), paper.inverse[0](o, o2), atol=1e-4)


def test_q_starts_and_the_target_is_copied_on_the_schedules_steps_also_when_a_trainer_runs_a_bags_updates_at_once():
    """A trainer ingests a bag and runs its updates with `step` at the bag's end: Q must still start at
    learning_starts and the target be copied every target_update steps of the schedule (one update per
    update_every steps from batch_size on), not once per bag."""
    cfg = DqnConfig(batch_size=8, update_every=4, learning_starts=100, target_update=40, bf16=False)
    agent = SugarlDqnAgent(3, FoveaGrid(84, 50), 1, cfg, "boxing", "cpu", seed=0)
    replay = agent.replay(seed=0)
    rng = np.random.default_rng(0)
    replay.add_first(rng.integers(0, 256, (84, 84, 1), dtype=np.uint8))
    for _ in range(400):
        replay.add_step(np.array([rng.integers(3)], np.float32), np.array([rng.integers(16)], np.float32), 1.0,
                        rng.integers(0, 256, (84, 84, 1), dtype=np.uint8), False, False)
    agent.step = 400                       # the whole bag ingested at once
    assert agent.updates_due() == (400 - 8) // 4
    copies = []
    agent.q_target.load_state_dict = lambda state, _load=agent.q_target.load_state_dict: copies.append(agent.updates) or \
        _load(state)
    while agent.updates_due():
        agent.update(replay.sample())
    # update k (1-based) falls due at step 8 + 4k: Q from 8 + 4k >= 100 (k >= 23), a copy at each multiple of 40
    assert agent.q_updates == 98 - 22
    assert copies == [k for k in range(1, 99) if (8 + 4 * k) // 40 > (8 + 4 * (k - 1)) // 40]
    assert len(copies) == (8 + 4 * 98) // 40


def test_a_resumed_run_refills_its_empty_replay_before_it_learns_again_and_its_schedule_stays_on_its_steps(tmp_path):
    """`sugarl-atari train --resume` starts from a checkpoint with an empty replay: the updates that fall due
    before it holds `refill` steps are skipped (a few fresh transitions would be learnt over and over), the
    ones after run on the schedule's steps, and Q's target copies stay where a run without the stop has them."""
    from sugarl_ros.core.agents.loop import run

    cfg = DqnConfig(batch_size=8, update_every=2, learning_starts=100, target_update=40, frame_stack=2, beta=0.5,
                    replay_size=1000, bf16=False)
    agent = SugarlDqnAgent(3, FovealMotion().grid, 1, cfg, "toy", seed=0)
    run(FovealMotion(seed=0), agent, 300, agent.replay(0))
    assert agent.updates == (300 - 8) // 2
    agent.save(tmp_path / "dqn.pt")
    for refill, first_after in ((100, range(95, 101)), (0, range(1, 10))):
        again, seen = load_dqn(tmp_path / "dqn.pt"), []
        replay = again.replay(1)
        run(FovealMotion(seed=1), again, 200, replay, on_update=lambda m: seen.append((again.step - 300, len(replay))),
            refill=refill)
        # the first update once the replay holds `refill` steps (without: a batch, and the owed updates one a step)
        assert seen[0][0] in first_after and seen[0][1] >= max(refill, 9), seen[:3]
        if refill:   # then one per update_every steps
            assert [b - a for (a, _), (b, _) in zip(seen, seen[1:])] == [2] * (len(seen) - 1), seen
        assert again.updates_due() == 0 and again.schedule_step == 8 + ((500 - 8) // 2 + 1) * 2
        assert again._last_copy == (again.schedule_step - 2) // 40, "the target copies on the schedule's steps"
        assert (again.updates, again.skipped) == (agent.updates + len(seen), (500 - 8) // 2 - agent.updates - len(seen))
    again.save(tmp_path / "again.pt")
    assert load_dqn(tmp_path / "again.pt").skipped == again.skipped
