"""TrainerCore and its bag reader without a graph, on bags written by factories.write_bags: what a resume
keeps and redoes, independent of any kill's timing, and a bag with a step missing."""
from __future__ import annotations

import csv

import pytest

from factories import copy_bag, trainer_config, write_bags
from sugarl_ros.core.bags import BagError, header_stamp
from sugarl_ros.core.config import AgentConfig
from sugarl_ros.core.ingest import Fit, trainable
from sugarl_ros.core.trainer import TrainerCore

SMALL = dict(hidden_dim=64, feature_dim=32, batch_size=8, learning_starts=0, bf16=False)


def test_a_resume_cuts_the_update_rows_at_the_checkpoints_update_and_redoes_the_rest_once(tmp_path):
    """Without a graph or a kill's timing: train past a checkpoint, stop without another (as a SIGKILL
    would), resume: updates.csv keeps the rows up to the checkpoint's update, and the redone ones once."""
    write_bags(tmp_path / "bags" / "actor_0", episodes=2, steps=6)
    cfg = trainer_config(agent=AgentConfig(**SMALL), bag_dirs=(str(tmp_path / "bags" / "*"),),
                         checkpoint_dir=str(tmp_path / "ckpt"), max_updates=7, checkpoint_every=3, acting_every=100,
                         retain_memory=False)
    rows = lambda: [int(r["update"]) for r in csv.DictReader(open(tmp_path / "ckpt" / "metrics" / "updates.csv"))]  # noqa: E731
    first = TrainerCore(cfg)
    first.scan()
    first.train(budget_s=60)
    assert first.agent.updates == 7 and first.saved_updates == 6 and rows() == list(range(1, 8))
    first.close()                       # no checkpoint at the end: updates 7 are lost, as in a kill
    again = TrainerCore(cfg)
    assert again.agent.updates == 6 and rows() == list(range(1, 7)), "cut at the checkpoint's update"
    again.scan()
    again.train(budget_s=60)
    assert again.agent.updates == 7 and rows() == list(range(1, 8)), "the lost update redone, logged once"
    again.close()


def test_a_bag_missing_one_steps_observation_set_is_refused_naming_the_jump(tmp_path):
    """Every stream of one step of an episode is gone (as a recorder that lost it would leave the bag):
    the trainer would learn a transition across two steps, so the bag is refused, naming where."""
    bag = write_bags(tmp_path / "bags", episodes=1, steps=6)[0]
    episodes, _ = trainable(bag, Fit())
    assert [o.step for o in episodes.episodes[0]] == list(range(7))
    missing = episodes.episodes[0][3].stamp
    copy_bag(bag, tmp_path / "gap", drop=lambda topic, raw: not topic.endswith("sim/description") and header_stamp(raw) == missing)
    with pytest.raises(BagError, match="jumps from step 2 to 4"):
        trainable(tmp_path / "gap", Fit())
