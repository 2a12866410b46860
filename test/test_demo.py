"""`make demo`'s pipeline at toy sizes (--quick): collect -> train -> evaluate -> report, every number
in the report read from the files the run wrote."""
from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path


def test_the_quick_demo_collects_trains_evaluates_and_reports_from_its_own_files(tmp_path, ros_domain):
    out = tmp_path / "runs" / "demo"
    proc = subprocess.run([sys.executable, "-m", "sugarl_ros.tools.demo", "--out", str(out), "--quick"],
                          capture_output=True, text=True, timeout=900, cwd=Path(__file__).resolve().parents[1])
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-3000:]
    report = (out / "report.md").read_text()
    metrics = json.loads((out / "eval" / "metrics.json").read_text())
    state = json.loads((out / "checkpoints" / "trainer_state.json").read_text())
    updates = list(csv.DictReader(open(out / "checkpoints" / "metrics" / "updates.csv")))
    assert state["updates"] == len(updates) == 20
    assert f"{state['transitions']} agent steps collected" in report and f"{state['updates']} updates" in report
    fixed = metrics["results"]["fixed"]["sideview"]
    row = f"| fixed | sideview | {fixed['mean_return']:.2f} | {fixed['success_rate']:.2f} | {fixed['gripper_in_view_rate']:.2f} |"
    assert row in report
    for image in ("checkpoints/metrics/learning_curves.png", "eval/eval.png", "eval/gaze.png", "observations.png"):
        assert f"]({image})" in report and (out / image).stat().st_size > 1000, image
