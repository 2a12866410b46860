"""The loop without ROS (pure): an agent of any family playing and learning in a foveal env, the same
transitions the bridge, the pvm node and the trainer make of it through ROS."""
from __future__ import annotations

import numpy as np

from sugarl_ros.core.pvm import PVMBuffer
from sugarl_ros.core.replay import ReplayBuffer

_IDENTITY = np.eye(4)   # a 2D view's pose: the canvas already places the crop


def run(env, agent, steps: int, replay: ReplayBuffer | None = None, explore: bool = True,
        on_episode=None, on_update=None, stop_after: int | None = None, refill: int = 0, on_step=None) -> list[dict]:
    """Play `steps` agent steps of a foveal env (ActiveAtariEnv's API: reset, step, canvas, grid; the
    DMC env's too) with an agent of any family (`act`, `updates_due`, `update`); with a replay, store
    every transition and learn as the agent's schedule says (its updates due, once a batch fits).
    `refill`: the updates that fall due before the replay holds this many transitions are skipped
    (`skip_due`, SUGARL-DQN's and SUGARL-SAC's; a resumed run's empty replay refills to `learning_starts`
    first, as a fresh run's does). The PVM is the pvm node's (`PVMBuffer` over the canvases).

    Returns one dict per finished episode (in Atari training a lost life ends one): steps, return (the
    env's score over it, info["raw_reward"]), the sensory options applied (info["move"] where the env
    thresholds a continuous sensory action into a move, else the option asked), `seen`, how often each
    pixel was inside the crop (frame, frame) int, and `in_view`, on how many steps the crop showed each
    of the game's objects (info["in_view"]; empty without a RAM map), `in_view_best` on how many the best
    cell would have (info["in_view_best"]: the oracle's). `on_episode(record)` and `on_update(metrics)` are
    called as they come, and `on_step(o_t, motor, o_t+1, info)` after each step within an episode (the PVM
    observations); `stop_after` ends the loop after that many episodes."""
    pvm = PVMBuffer(agent.cfg.frame_stack, agent.cfg.pvm_mode)
    episodes: list[dict] = []
    episode, done = 0, True
    for _ in range(steps):
        if done:
            obs, _ = env.reset()
            canvas = env.canvas(obs)
            pvm.add(episode, canvas, None, _IDENTITY)
            if replay is not None:
                replay.add_first(canvas, key=f"{agent.seed}/{len(episodes)}")
            record = {"steps": 0, "return": 0.0, "options": [], "seen": env.grid.seen(obs["position"]).astype(np.int64),
                      "in_view": {}, "in_view_best": {}}
            observation = pvm.observation()
        motor, sensory = agent.act(observation, explore=explore, episode_step=record["steps"])
        obs, reward, terminated, truncated, info = env.step({"motor": motor, "sensory": sensory})
        canvas = env.canvas(obs)
        done = terminated or truncated
        record["steps"] += 1
        record["return"] += float(info.get("raw_reward", reward))
        record["options"].append(info.get("move", sensory))
        record["seen"] += env.grid.seen(obs["position"])
        for key in ("in_view", "in_view_best"):   # steps whose crop (whose best cell) shows each object
            for name, shown in info.get(key, {}).items():
                record[key][name] = record[key].get(name, 0) + int(shown)
        if replay is not None:
            replay.add_step(np.atleast_1d(np.asarray(motor, np.float32)), np.atleast_1d(np.asarray(sensory, np.float32)),
                            reward, canvas, terminated, truncated)
            if agent.updates_due() and len(replay) < refill:
                agent.skip_due()
            elif agent.updates_due() and len(replay) > agent.cfg.batch_size:
                metrics = agent.update(replay.sample())
                if on_update is not None:
                    on_update(metrics)
        if done:
            episodes.append(record)
            episode += 1
            if on_episode is not None:
                on_episode(record)
            if stop_after is not None and len(episodes) >= stop_after:
                break
        else:
            pvm.add(episode, canvas, None, _IDENTITY)
            before, observation = observation, pvm.observation()
            if on_step is not None:
                on_step(before, motor, observation, info)
    return episodes
