"""TrainerCore without a graph, on bags written by factories.write_bags: what its resume keeps and redoes,
independent of any kill's timing."""
from __future__ import annotations

import csv

from factories import trainer_config, write_bags
from sugarl_ros.core.config import AgentConfig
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
