"""Replay: uint8 single frames, stacks rebuilt with zero fill, n-step targets cut correctly at episode ends."""
import numpy as np
import pytest

from sugarl_ros.core.replay import ReplayBuffer

GAMMA, N, B = 0.9, 3, 3


def frame(i: int) -> np.ndarray:
    """A frame that encodes its stream index in every pixel (1-based so zero means 'zero-filled')."""
    return np.full((4, 4, 3), i + 1, np.uint8)


def build(episodes):
    """episodes: list of (rewards, end) with end in {'terminated', 'truncated', 'open'}."""
    rb = ReplayBuffer(100, (4, 4), motor_dim=2, frame_stack=B, n_step=N, seed=0)
    index, layout = 0, []
    for rewards, end in episodes:
        start = index
        rb.add_first(frame(index))
        for k, r in enumerate(rewards):
            last = k == len(rewards) - 1
            index += 1
            rb.add_step(np.full(2, index / 100), np.zeros(5), r, frame(index),
                        terminated=last and end == "terminated", truncated=last and end == "truncated")
        layout.append((start, rewards, end))
        index += 1
    return rb, layout


def expected(layout):
    """Hand-computed n-step targets of every transition whose future is stored."""
    out = {}
    for start, rewards, end in layout:
        for k in range(len(rewards)):
            steps = min(N, len(rewards) - k)
            if end == "open" and steps < N:
                continue  # the future of this transition is not stored yet
            ret = sum(GAMMA ** j * rewards[k + j] for j in range(steps))
            hits_terminal = end == "terminated" and k + steps == len(rewards)
            out[start + k] = (ret, steps, not hits_terminal, start + k + steps)
    return out


def test_every_sampled_target_equals_the_hand_computed_n_step_target():
    rb, layout = build([([1.0, 2.0, 3.0, 4.0, 5.0], "terminated"), ([0.5, -1.0, 2.0, 1.5], "truncated"),
                        ([1.0, 1.0, 1.0, 1.0, 1.0], "open")])
    want = expected(layout)
    assert sorted(rb.valid_indices()) == sorted(want)
    t = np.array(sorted(want))
    batch = rb.gather(t)
    returns = (batch.rewards * batch.step_mask * GAMMA ** np.arange(N)).sum(1)
    for i, ti in enumerate(t):
        ret, steps, bootstrap, boot_index = want[ti]
        assert returns[i] == pytest.approx(ret), f"return of t={ti}"
        assert (batch.steps[i], batch.bootstrap[i]) == (steps, bootstrap), f"n' and bootstrap of t={ti}"
        assert batch.next_obs[i, -1, 0, 0, 0] == boot_index + 1, f"bootstrap observation of t={ti} is o_(t+n')"
        np.testing.assert_array_equal(batch.seq_frames[i, : steps + 1, 0, 0, 0], np.arange(ti, ti + steps + 1) + 1)
        assert np.all(batch.seq_frames[i, steps + 1:] == 0), "o_t..o_t+n' then zeros past the episode end"
    # The reference code bootstrapped from o_(t+1) with gamma^2: check we never do.
    mid = list(t).index(0)
    assert batch.next_obs[mid, -1, 0, 0, 0] == 3 + 1 and batch.steps[mid] == 3


def test_no_transition_whose_future_is_not_stored_is_sampled():
    rb, _ = build([([1.0, 1.0], "open")])
    assert len(rb.valid_indices()) == 0
    with pytest.raises(RuntimeError):
        rb.sample(4)
    rb.add_step(np.zeros(2), np.zeros(5), 1.0, frame(3), False, False)
    assert list(rb.valid_indices()) == [0]


def test_stacks_are_rebuilt_from_single_frames_with_zero_fill_at_episode_start():
    rb, layout = build([([1.0, 1.0, 1.0], "terminated"), ([1.0, 1.0, 1.0, 1.0], "truncated")])
    batch = rb.gather(np.array([0, 1, 4, 6]))
    pixel = batch.obs[:, :, 0, 0, 0]
    np.testing.assert_array_equal(pixel[0], [0, 0, 1])        # first obs: two zero slots
    np.testing.assert_array_equal(pixel[1], [0, 1, 2])
    np.testing.assert_array_equal(pixel[2], [0, 0, 5])        # a new episode never sees the old one
    np.testing.assert_array_equal(pixel[3], [5, 6, 7])
    assert batch.obs.dtype == np.uint8 and rb.frames.dtype == np.uint8


def test_sampling_copies_no_frames_and_the_blank_slot_stays_zero():
    """A batch indexes the replay's frame store (the agent gathers its windows from it in one copy); the
    spare slot that stands for "no frame" is never written, also when the ring wraps around."""
    rb = ReplayBuffer(10, (4, 4), motor_dim=2, frame_stack=B, n_step=N, seed=0)
    rb.add_first(frame(0))
    for k in range(20):
        rb.add_step(np.zeros(2), np.zeros(5), 1.0, frame(k + 1), False, k % 4 == 3)
        if k % 4 == 3:
            rb.add_first(frame(k + 1))
    batch = rb.sample(8)
    assert batch.frame_store is rb.frames and rb.frames.shape[0] == rb.capacity + 1
    assert not rb.frames[-1].any(), "the blank slot was written"
    assert not any(isinstance(v, np.ndarray) and v.ndim >= 4 for k, v in vars(batch).items() if k != "frame_store")


def test_a_full_ring_samples_only_transitions_whose_frames_are_all_still_stored():
    """Capacity 12, four episodes of 5 observations (stream indices 0..19): slots of 0..7 are overwritten.
    An observation whose B-1 predecessors in its episode were overwritten is not sampled (a zero-filled
    history would pass for an episode start); every other stack holds exactly its true frames."""
    rb = ReplayBuffer(12, (4, 4), motor_dim=2, frame_stack=B, n_step=N, seed=0)
    starts = []
    for e in range(4):
        starts.append(rb.total)
        rb.add_first(frame(rb.total))
        for k in range(4):
            rb.add_step(np.zeros(2), np.zeros(5), 1.0, frame(rb.total), False, k == 3)
    first = rb.total - rb.capacity                                   # 8: oldest stored observation
    start_of = lambda i: max(s for s in starts if s <= i)            # noqa: E731
    want = [t for t in range(first, rb.total) if t - start_of(t) < 4              # an action was taken at t
            and min(t - start_of(t), B - 1) <= t - first]                         # its history is stored
    assert list(rb.valid_indices()) == want == [10, 11, 12, 13, 15, 16, 17, 18]
    batch = rb.gather(np.array(want))
    for i, t in enumerate(want):
        history = [j + 1 if j >= start_of(t) else 0 for j in range(t - B + 1, t + 1)]
        np.testing.assert_array_equal(batch.obs[i, :, 0, 0, 0], history, err_msg=f"stack of t={t}")
    assert np.all(batch.step_mask.sum(1) >= 1)


def test_a_100k_buffer_of_84x84_frames_fits_in_3_gb():
    rb = ReplayBuffer(100_000, (84, 84), motor_dim=7)
    assert rb.nbytes < 3e9
