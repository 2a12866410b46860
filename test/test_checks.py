"""core/checks.py without ROS: every rule rejects one input by its kind, and the good input passes.

The fuzzer (test_fuzz.py) sends hostile messages to the running nodes; this tier checks the rules
themselves, one rejected input each, so a rule turned off shows here in milliseconds."""
from __future__ import annotations

from types import SimpleNamespace as Msg

import numpy as np
import pytest

from sugarl_ros.core import checks
from sugarl_ros.core.checks import FUTURE_S, NS_PER_S, InputRejected, StepOrder

CLOCK = 100 * NS_PER_S


def stamp(ns: int) -> Msg:
    return Msg(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


def image(encoding="rgb8", width=4, height=3, step=None, data=None, at=CLOCK) -> Msg:
    step = width * checks.PIXEL_BYTES.get(encoding, 3) if step is None else step
    return Msg(header=Msg(stamp=stamp(at)), encoding=encoding, width=width, height=height, step=step,
               data=bytes(height * step) if data is None else data, is_bigendian=False)


def depth(values: np.ndarray) -> Msg:
    raw = values.astype("<f4").tobytes()
    return image("32FC1", values.shape[1], values.shape[0], data=raw)


def pose(position=(0.0, 0.0, 1.0), orientation=(1.0, 0.0, 0.0, 0.0)) -> Msg:
    (x, y, z), (w, qx, qy, qz) = position, orientation
    return Msg(header=Msg(stamp=stamp(CLOCK)), pose=Msg(position=Msg(x=x, y=y, z=z), orientation=Msg(w=w, x=qx, y=qy, z=qz)))


def info(episode=0, step=1, reward=0.0, at=CLOCK) -> Msg:
    return Msg(header=Msg(stamp=stamp(at)), episode_id=episode, step=step, reward=reward)


def rejected(kind: str, call) -> None:
    with pytest.raises(InputRejected) as err:
        call()
    assert err.value.kind == kind, (err.value.kind, str(err.value))


def test_good_pieces_pass_every_rule():
    order = StepOrder()
    checks.check_piece("g/camera/image_raw", image(), CLOCK, (4, 3))
    checks.check_piece("g/camera/depth", depth(np.ones((3, 4))), CLOCK, (4, 3))
    checks.check_piece("g/camera/camera_info", Msg(header=Msg(stamp=stamp(CLOCK)), k=[60, 0, 2, 0, 60, 1.5, 0, 0, 1]), CLOCK)
    checks.check_piece("g/camera/pose", pose(), CLOCK)
    checks.check_piece("g/sim/step_info", info(), CLOCK, order=order)
    checks.check_piece("g/camera/image_raw", image("mono8"), CLOCK)


@pytest.mark.parametrize("kind, call", [
    ("image_raw_stamp_zero", lambda: checks.check_piece("g/camera/image_raw", image(at=0), CLOCK)),
    ("image_raw_stamp_future", lambda: checks.check_piece("g/camera/image_raw", image(at=CLOCK + int(FUTURE_S + 1) * NS_PER_S), CLOCK)),
    ("image_raw_encoding", lambda: checks.check_piece("g/camera/image_raw", image("mono16"), CLOCK)),
    ("image_raw_empty", lambda: checks.check_piece("g/camera/image_raw", image(width=0), CLOCK)),
    ("image_raw_step", lambda: checks.check_piece("g/camera/image_raw", image(step=11), CLOCK)),
    ("image_raw_data_length", lambda: checks.check_piece("g/camera/image_raw", image(data=bytes(5)), CLOCK)),
    ("image_raw_size_changed", lambda: checks.check_piece("g/camera/image_raw", image(width=5), CLOCK, (4, 3))),
    ("depth_encoding", lambda: checks.check_piece("g/camera/depth", image("rgb8"), CLOCK)),
    ("depth_values", lambda: checks.check_piece("g/camera/depth", depth(np.full((3, 4), -1.0)), CLOCK)),
    ("depth_values", lambda: checks.check_piece("g/camera/depth", depth(np.full((3, 4), np.nan)), CLOCK)),
    ("camera_info_k", lambda: checks.check_piece("g/camera/camera_info", Msg(header=Msg(stamp=stamp(CLOCK)), k=[0.0] * 9), CLOCK)),
    ("pose_not_finite", lambda: checks.check_piece("g/camera/pose", pose(position=(np.inf, 0, 0)), CLOCK)),
    ("pose_quaternion", lambda: checks.check_piece("g/camera/pose", pose(orientation=(2.0, 0, 0, 0)), CLOCK)),
    ("step_info_values", lambda: checks.check_piece("g/sim/step_info", info(reward=np.nan), CLOCK, order=StepOrder())),
    ("step_info_values", lambda: checks.check_piece("g/sim/step_info", info(step=-1), CLOCK, order=StepOrder())),
    ("step_info_values", lambda: checks.check_piece("g/sim/step_info", info(episode=-1), CLOCK, order=StepOrder())),
])
def test_each_rule_rejects_its_input_by_kind(kind, call):
    rejected(kind, call)


def test_step_infos_never_go_back_but_a_repeat_of_the_newest_set_passes():
    order = StepOrder()
    order.taken(3, 5, CLOCK)
    order.check("sim/step_info", info(3, 5, at=CLOCK), CLOCK)          # the bridge republished the pending set
    order.check("sim/step_info", info(3, 6, at=CLOCK + 1), CLOCK + 1)
    order.check("sim/step_info", info(4, 0, at=CLOCK + 1), CLOCK + 1)
    rejected("step_info_other_episode", lambda: order.check("sim/step_info", info(2, 9, at=CLOCK + 1), CLOCK + 1))
    rejected("step_info_other_episode", lambda: order.check("sim/step_info", info(3, 5, at=CLOCK + 1), CLOCK + 1))


def test_a_pvm_observation_must_be_of_the_agents_mode_and_frames_and_its_arrays_match():
    def observation(mode="stack", frames=3, valid=3, images=3, width=4):
        return Msg(mode=mode, num_frames=frames, valid=[True] * valid, poses=[None] * frames, stamps=[1] * frames,
                   frames=[image(width=width if i else 4) for i in range(images)])
    checks.check_pvm_observation("pvm/observation", observation(), "stack", 3)
    checks.check_pvm_observation("pvm/observation", observation("max", images=1), "max", 3)
    rejected("pvm_mismatch", lambda: checks.check_pvm_observation("pvm/observation", observation("max"), "stack", 3))
    rejected("pvm_mismatch", lambda: checks.check_pvm_observation("pvm/observation", observation(frames=2), "stack", 3))
    rejected("pvm_shape", lambda: checks.check_pvm_observation("pvm/observation", observation(valid=2), "stack", 3))
    rejected("pvm_shape", lambda: checks.check_pvm_observation("pvm/observation", observation(images=2), "stack", 3))
    rejected("observation_size_changed",
             lambda: checks.check_pvm_observation("pvm/observation", observation(width=5), "stack", 3))
