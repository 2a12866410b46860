"""metrics.py: a resumed run appends its rows under the columns its CSV already has."""
from __future__ import annotations

import csv

from sugarl_ros.core.metrics import MetricsLog


def test_a_resumed_run_writes_its_rows_in_the_order_of_the_existing_header_and_adds_new_columns(tmp_path):
    (tmp_path / "updates.csv").write_text("update,loss\n1,0.5\n")     # an older run's column order, no `beta`
    log = MetricsLog(tmp_path, tensorboard=False)
    log.row("updates", ("loss", "update", "beta"), {"update": 2, "loss": 0.25, "beta": 0.1}, 2)
    log.close()
    rows = list(csv.DictReader(open(tmp_path / "updates.csv")))
    assert [(r["update"], r["loss"], r["beta"]) for r in rows] == [("1", "0.5", ""), ("2", "0.25", "0.1")]
    assert (tmp_path / "updates.csv").read_text().splitlines()[0] == "update,loss,beta"
