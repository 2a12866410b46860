"""`make demo`'s pipeline at toy sizes (--quick): for both parts (learning to look, joint SUGARL on Lift)
collect -> train -> evaluate -> report, every number in the report read from the files the runs wrote."""
from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path


def test_the_quick_demo_collects_trains_evaluates_and_reports_both_parts_from_their_own_files(tmp_path, ros_domain):
    out = tmp_path / "runs" / "demo"
    (out / "look").mkdir(parents=True)   # a previous demo there: a rerun must not silently continue it
    (out / "look" / "config.yaml").write_text("# the previous demo's\n")
    proc = subprocess.run([sys.executable, "-m", "sugarl_ros.tools.demo", "--out", str(out), "--quick"],
                          capture_output=True, text=True, timeout=1500, cwd=Path(__file__).resolve().parents[1])
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-3000:]
    report = (out / "report.md").read_text()
    kept = out.with_name("demo.1")
    assert (kept / "look" / "config.yaml").read_text() == "# the previous demo's\n", "the previous demo is kept whole"
    said = f"demo in {out}; the previous one there is kept as {kept}"
    assert f"fresh {said}" in proc.stdout and report.split("\n\n")[1].startswith(f"Fresh {said}"), report[:500]
    for part in ("look", "lift"):
        run = out / part
        metrics = json.loads((run / "eval" / "metrics.json").read_text())
        state = json.loads((run / "checkpoints" / "trainer_state.json").read_text())
        updates = list(csv.DictReader(open(run / "checkpoints" / "metrics" / "updates.csv")))
        assert state["updates"] == len(updates) == 20
        assert f"{state['transitions']} agent steps collected" in report and f"{state['updates']} updates" in report
        assert set(metrics["results"]) == {"learned", "random", "fixed", "raster"}
        fixed = metrics["results"]["fixed"]["sideview"]
        ci = fixed["ci95"]["arm_visible_fraction"]
        cell = f"| fixed | sideview | {fixed['iqm']['arm_visible_fraction']:.2f} [{ci[0]:.2f}, {ci[1]:.2f}] |"
        assert cell in report, cell
        for image in ("checkpoints/metrics/learning_curves.png", "eval/eval.png", "eval/gaze.png",
                      "observations_first.png", "observations_last.png", "gaze_training.png"):
            assert f"]({part}/{image})" in report and (run / image).stat().st_size > 1000, (part, image)
    from sugarl_ros.core.launch_config import load, parameters_of

    trainer = parameters_of(load(str(out / "look" / "config.yaml"), [])[1], "trainer")
    assert trainer["motor_policy"] == "random" and trainer["env_reward_weight"] == 0.0
    assert "Learning to look" in report and "Joint SUGARL on Lift" in report
    assert "never fell below the blind guess" in report or "first fell below the blind guess" in report

    # --resume continues the demo there, and says so: the finished trainer trains no more
    updates_csv = (out / "look" / "checkpoints" / "metrics" / "updates.csv").read_text()
    proc = subprocess.run([sys.executable, "-m", "sugarl_ros.tools.demo", "--out", str(out), "--quick", "--only", "look", "--resume"],
                          capture_output=True, text=True, timeout=900, cwd=Path(__file__).resolve().parents[1])
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-3000:]
    report = (out / "report.md").read_text()
    assert f"resuming the demo in {out} (--resume)" in proc.stdout and "Resumed (--resume) at update 20" in report, report[:800]
    assert (out / "look" / "checkpoints" / "metrics" / "updates.csv").read_text() == updates_csv
    assert not out.with_name("demo.2").exists()
