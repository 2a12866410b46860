"""Learning, shown on small deterministic image tasks (test/toy_tasks.py), each pooled over seeds:

- the inverse model recovers the motor action from what moved, and scores views that show the moving
  object higher than views that do not;
- through the real `SugarlAgent.act` / `update` loop: (a) the motor policy learns to reach a visible
  target; (b) it learns a far reward only through the bootstrap term; (c) with random motor actions and
  env reward 0, the sensory policy trained on beta * r_sugarl alone keeps the object the motor action
  moves in view more often than a random camera;
- a held-out r_sugarl gives a memorisable view no advantage, unlike a model's own training reward.

Each test runs its seeds side by side (test/toy_runs.py, one torch thread each) and holds the pooled
value to a margin set from the spread over eight seeds that `bench/toys.py` measures; the per-seed values
are written beside each margin (2-core AMD EPYC without AVX-512, fp32, unless said).
"""
import dataclasses

import numpy as np
import pytest
import torch

from hardware import needs_bf16
from sugarl_ros.core.agents.networks import InverseModel, native_bf16
from sugarl_ros.core.config import PRECISIONS, AgentConfig
from sugarl_ros.core.replay import fold_of
from toy_runs import TOYS, pooled, square_pairs

pytestmark = pytest.mark.slow
SIZE = 36
# The inverse-model and held-out toys run in each precision mode the agent offers (config.PRECISIONS:
# AgentConfig bf16, bf16_scope); the bf16 modes where this CPU can compute bf16 at all (forced on where it only
# emulates it: the agent alone would run them in fp32). The actor-critic toys (reach, corridor, track: minutes
# of CPU each) run in the mode the agent takes by itself on this CPU: bf16 convs where bf16 is native, fp32
# elsewhere (and with SUGARL_NO_BF16 set), so that each CPU kind's suite checks what its users run. test_agent
# checks each mode's update wherever it runs (fp32: the targets and losses by hand; bf16: Q, the targets and every
# head's output stay fp32 in each scope, the convolutions close to fp32's), and SUGARL-DQN's look toy
# (test_dqn.py) learns in both modes.
OWN_MODE = ["bf16 convs" if native_bf16(torch.device("cpu")) else "fp32"]


@pytest.fixture(params=[pytest.param(name, marks=() if name == "fp32" else needs_bf16) for name in PRECISIONS])
def precision(request):
    """The AgentConfig fields of one precision mode (toy_runs computes bf16 whenever a mode asks for it)."""
    return PRECISIONS[request.param]


@pytest.mark.parametrize("frames", ["pair", "difference"])
def test_inverse_model_learns_the_action_and_prefers_views_of_the_moving_object(precision, frames):
    """Also checks that learning under bfloat16 autocast (the fast CPU paths) is unchanged, and that the
    model learns from the frame difference (`inverse_frames: difference`) as from the pair."""
    from toy_runs import in_processes, inverse_run

    runs = in_processes(inverse_run, [(seed, precision, frames) for seed in TOYS["inverse"].seeds])
    print(f"inverse model ({frames}): error / mean-action error, r_sugarl seen - unseen per seed {runs}")
    # measured per seed 0..4, pair: error ratio 0.022 0.023 0.023 0.022 0.025, seen - unseen 0.57 1.03 0.37 0.78 0.42;
    # difference: ratio 0.027 0.021 0.021 0.023 0.026, seen - unseen 0.33 0.40 0.35 0.31 0.33
    assert np.mean([ratio for ratio, _ in runs]) < 0.25, runs
    assert np.mean([gap for _, gap in runs]) > TOYS["inverse"].margin, runs


def test_the_difference_input_reads_the_next_frame_and_the_motion():
    """inverse_frames difference reads (o_t+1, o_t+1 - o_t): the same model on the pair (o_t, o_t+1) gives
    what a pair model with its weights gives on the frames o_t+1 and o_t+1 - o_t (offset by 127.5, which
    its pixel scaling x / 255 - 0.5 turns into (o_t+1 - o_t) / 255); a pair without motion gives the
    difference channels nothing to read."""
    torch.manual_seed(0)
    cfg = AgentConfig(hidden_dim=32, feature_dim=16, inverse_input="own_encoder", inverse_readout="pool", bf16=False)
    diff = InverseModel(2, SIZE, 0, dataclasses.replace(cfg, inverse_frames="difference"))
    pair = InverseModel(2, SIZE, 0, cfg)
    pair.load_state_dict(diff.state_dict())
    f, g, _ = square_pairs(8, np.random.default_rng(1))
    with torch.no_grad():
        torch.testing.assert_close(diff(f, g), pair(g, g - f + 127.5), atol=1e-5, rtol=1e-4)
        assert not torch.allclose(diff(f, g), diff(g, g), atol=1e-3)        # the motion changes the prediction
        moving = diff(g, g)
        diff.encoder.first.weight[:, 3:] = 0.0
        torch.testing.assert_close(diff(g, g), moving)                     # no motion: the difference reads 0


@pytest.mark.parametrize("precision", OWN_MODE, indirect=True)
def test_motor_policy_learns_to_reach_a_visible_target(precision):
    mean, runs = pooled("reach", precision)
    print(f"reach: (learned, random) return per seed {runs}; pooled learned - random {mean:.2f}")
    # measured learned - random per seed 0..7: 5.07 3.57 6.55 6.62 5.94 6.18 5.74 5.83 (mean 5.69, sd 0.99;
    # AMD EPYC, AVX2, fp32); bf16 convs (AVX512-BF16): 5.12 4.93 6.37 6.08 5.69 6.07 5.92 5.95 (mean 5.77,
    # sd 0.50); with the critic learning rate 0 (one seed): -5.2
    assert mean > TOYS["reach"].margin, runs


@pytest.mark.parametrize("precision", OWN_MODE, indirect=True)
def test_motor_policy_learns_a_far_reward_only_through_the_bootstrap_term(precision):
    """Corridor: the right end (1.0) lies 5 steps from the start, beyond the 3-step return; the left end
    (0.1) one step away. Both are true terminals. Trained off-policy on random motor actions, the greedy
    motor policy walks to the far end."""
    mean, runs = pooled("corridor", precision)
    print(f"corridor: far end reached (learned, random) per seed {runs}")
    # measured (fp32, AMD EPYC, AVX2) per seed 0..7: 1 1 1 1 0 1 1 1, seeds 8..12 (3,000 steps) 1 1 1 1 1, random
    # ~0.07; bf16 convs (AVX512-BF16) seeds 0..7: 1 1 1 1 0 1 1 1; with the bootstrap zeroed (batch.bootstrap all
    # False, seeds 0, 1): 0 0. Trained on its own actions instead (the corridor unlit), seeds 0..7 gave 0 1 1 0 1 0 1 1.
    assert mean > TOYS["corridor"].margin and np.mean([r for _, r in runs]) < 0.3, runs


# not in bf16 all_but_outputs: there the object stayed in view 0.51 against 0.38 for a random camera
# (2026-12-19, AVX512-BF16, one seed at 2,100 steps), which is why that scope is not the default
@pytest.mark.parametrize("precision", OWN_MODE, indirect=True)
def test_sensory_policy_learns_to_keep_the_moved_object_in_view_from_r_sugarl_alone(precision):
    """Track (3,000 agent steps a seed): the learned camera keeps the object in view more often than a
    random camera."""
    mean, runs = pooled("track", precision)
    print(f"track: object in view (learned, random) per seed {runs}; pooled learned - random {mean:.3f}")
    # measured learned - random per seed 0..7: 0.227 0.207 0.244 0.264 0.252 0.206 0.308 0.265 (mean 0.247, sd 0.033);
    # bf16 convs (AVX512-BF16): 0.181 0.201 0.278 0.239 0.077 0.121 0.241 0.240 (mean 0.197, sd 0.068);
    # every learning rate 1e-9 (nothing learns; seeds 0, 1): -0.129, -0.083. At the 2,100 steps this test took
    # before, seeds 0..5 gave 0.134 0.133 0.299 0.175 0.279 -0.038.
    assert mean > TOYS["track"].margin, runs


def test_held_out_r_sugarl_gives_a_memorisable_view_no_advantage_unlike_a_models_own_training_reward(precision):
    """The motor action is invisible: `textured` episodes show fresh noise unrelated to it (every pair is
    unique, easy to memorise), `blank` ones show nothing. Scored on its own training samples, a model
    memorises the textured pairs and pays that view; held out (cross-fitted), neither view tells the
    action and the textured one earns no more than the blank one."""
    keys = [f"{view}/{i}" for view in ("textured", "blank") for i in range(8)]
    assert {fold_of(k) for k in keys[:8]} == {fold_of(k) for k in keys[8:]} == {0, 1}, "both folds hold both views"
    _, runs = pooled("heldout", precision)
    print(f"r_sugarl per seed (held out, own samples): {runs}")
    # measured per seed 0..7, held out blank - textured: 0.129 0.149 0.118 0.232 0.060 0.166 0.254 0.098
    # (mean 0.151, sd 0.065); own samples textured - blank: 0.308 0.290 0.317 0.279 0.334 0.300 0.291 0.348
    assert np.mean([r[False]["textured"] - r[False]["blank"] for r in runs]) > 0.1, "the memorising model pays the textured view"
    assert np.mean([r[True]["blank"] - r[True]["textured"] for r in runs]) > TOYS["heldout"].margin, \
        "held out, the memorisable view earns nothing more"
