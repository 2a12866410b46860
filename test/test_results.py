"""docs/results.md is generated from the metrics files it names: numbers copied from them, the goal's
verdict computed from them, experiments not run said to be not run, and the sources kept beside it."""
from __future__ import annotations

import json
import shutil

from sugarl_ros.tools.results import write


def _row(iqm: float, low: float, high: float, per_seed: list[float]) -> dict:
    keys = ("arm_visible_fraction", "gripper_in_view_rate", "object_in_view_rate")
    return {"iqm": {k: iqm for k in keys}, "ci95": {k: [low, high] for k in keys}, "mean_return": 0.0,
            "seeds": [{"arm_visible_fraction": v} for v in per_seed]}


def _look(tmp_path, learned: tuple, random: tuple, name: str = "look", warmup_camera: str | None = None,
          inverse_frames: str = "difference") -> None:
    folder = tmp_path / "runs" / name
    (folder / "eval").mkdir(parents=True)
    rows = {"learned": learned, "random": random, "fixed": (0.0, 0.0, 0.0), "raster": (0.1, 0.05, 0.15)}
    results = {camera: {"sideview": _row(0.9, 0.8, 1.0, [0.9] * 3), "look_away": _row(*values, [values[0]] * 3)}
               for camera, values in rows.items()}
    (folder / "eval" / "metrics.json").write_text(json.dumps({"results": results, "episodes": 3, "horizon": 200, "seed": 1000}))
    (folder / "summary.json").write_text(json.dumps({"seeds": [0, 1, 2], "train_s": {"0": 1200.0, "1": 1260.0, "2": 1230.0},
                                                     "eval_s": 600.0}))
    seed = folder / "seed_0" / "checkpoints" / "metrics"
    seed.mkdir(parents=True)
    (seed / "updates.csv").write_text("update,inverse_heldout_error,inverse_blind_error,informative_since,nstep_r_sugarl\n"
                                      "1,0.30,0.286,-1,0.0\n2,0.12,0.286,2,0.25\n")
    if warmup_camera is not None:
        (folder / "seed_0" / "params").mkdir()
        (folder / "seed_0" / "params" / "trainer.yaml").write_text(
            f"/trainer:\n  ros__parameters:\n    learning_starts: 3000\n    warmup_camera: {warmup_camera}\n"
            f"    inverse_frames: {inverse_frames}\n")


def test_results_md_takes_its_numbers_and_verdicts_from_the_metrics_files(tmp_path):
    _look(tmp_path, learned=(0.62, 0.5, 0.7), random=(0.2, 0.1, 0.3))
    doc = write(tmp_path / "runs", tmp_path / "docs" / "results.md")
    text = doc.read_text()
    assert "| learned | look_away | 0.62 [0.50, 0.70] |" in text and "| random | look_away | 0.20 [0.10, 0.30] |" in text
    assert "Measured: 3.10x, CIs apart: **met**" in text
    assert "seed 0: 20.0 min" in text and "informative from update 2" in text
    assert "lift_sugarl | not run yet" in text and "(c) The paper's Lift run" in text and "Not run: it needs a CUDA" in text
    kept = tmp_path / "docs" / "results" / "look"
    assert json.loads((kept / "metrics.json").read_text())["results"]["learned"]["look_away"]["iqm"]["arm_visible_fraction"] == 0.62
    assert (kept / "seed_0_updates.csv").exists()


def test_a_goal_missed_or_a_baseline_that_wins_is_said_plainly(tmp_path):
    _look(tmp_path, learned=(0.3, 0.15, 0.45), random=(0.2, 0.1, 0.3))
    text = write(tmp_path / "runs", tmp_path / "docs" / "results.md").read_text()
    assert "Measured: 1.50x, CIs overlapping: **not met**" in text
    assert "From sideview the random camera keeps the arm in view at least as often as the learned one." in text


def test_the_ablations_set_each_run_with_its_choices_side_by_side(tmp_path):
    _look(tmp_path, learned=(0.62, 0.5, 0.7), random=(0.0, 0.0, 0.0), warmup_camera="sweep")
    _look(tmp_path, learned=(0.31, 0.0, 0.9), random=(0.0, 0.0, 0.0), name="look_still", warmup_camera="still")
    _look(tmp_path, learned=(0.12, 0.0, 0.3), random=(0.0, 0.0, 0.0), name="look_pair", warmup_camera="sweep",
          inverse_frames="pair")
    text = write(tmp_path / "runs", tmp_path / "docs" / "results.md").read_text()
    assert "| look | difference | sweep | 0.62 [0.50, 0.70] | 0.62, 0.62, 0.62 | 2 | n/a | n/a | n/a |" in text
    assert "| look_still | difference | still | 0.31 [0.00, 0.90] | 0.31, 0.31, 0.31 | 2 |" in text
    assert "| look_pair | pair | sweep | 0.12 [0.00, 0.30] | 0.12, 0.12, 0.12 | 2 |" in text
    assert "Training of look_pair" in text and "Training of look_still" in text
    (tmp_path / "runs" / "look_still" / "eval" / "metrics.json").unlink()
    text = write(tmp_path / "runs", tmp_path / "docs" / "results.md").read_text()
    assert "| look_still | | | not run yet (`python -m sugarl_ros.tools.results --run look_still`) | | | | | |" in text


def _lift(tmp_path, name: str, returns: list[float]) -> None:
    folder = tmp_path / "runs" / name
    (folder / "eval").mkdir(parents=True)
    row = lambda: dict(_row(0.5, 0.4, 0.6, [0.5, 0.5]), returns=returns, success_rate=0.0,  # noqa: E731
                       mean_return=sum(returns) / len(returns))
    results = {camera: {view: row() for view in ("sideview", "look_away")} for camera in ("learned", "random", "fixed", "raster")}
    results["fixed"]["sideview"]["iqm"]["gripper_in_view_rate"] = 0.9
    (folder / "eval" / "metrics.json").write_text(json.dumps({"results": results, "agent_step": 2200, "updates": 800}))
    (folder / "summary.json").write_text(json.dumps({"seeds": [0, 1], "train_s": {"0": 360.0, "1": 372.0}}))


def test_the_lift_section_compares_sugarl_with_each_baseline_and_says_where_one_wins(tmp_path):
    _lift(tmp_path, "lift_sugarl", [5.0, 5.2, 5.1, 4.9, 5.0, 5.3])
    _lift(tmp_path, "lift_random_view", [1.0, 1.2, 0.9, 1.1, 1.0, 0.8])     # clearly beaten
    _lift(tmp_path, "lift_no_sugarl", [6.0, 6.1, 5.9, 6.2, 6.0, 6.1])       # wins (IQM: the mean of the middle half)
    text = write(tmp_path / "runs", tmp_path / "docs" / "results.md").read_text()
    assert "| lift_sugarl | 2 | 2200 (800) | 5.08 [4.95, 5.23] / " in text and "| 6.1 min |" in text
    assert "lift_single_policy | not run yet" in text
    assert "From sideview, lift_sugarl does not beat lift_no_sugarl on return: 5.08 [4.95, 5.23] against 6.05 [" in text
    assert "does not beat lift_random_view" not in text
    assert "From sideview the fixed camera keeps the gripper in view at least as often as the learned one." in text


def test_a_section_whose_runs_are_absent_keeps_its_text_and_the_others_regenerate(tmp_path):
    """A fresh clone has no runs/: `--run look` there regenerates section (a) and keeps (b) as it was."""
    _look(tmp_path, learned=(0.62, 0.5, 0.7), random=(0.2, 0.1, 0.3))
    _lift(tmp_path, "lift_sugarl", [5.0, 5.2, 5.1, 4.9, 5.0, 5.3])
    doc = tmp_path / "docs" / "results.md"
    first = write(tmp_path / "runs", doc).read_text()
    lift = first[first.index("## (b)"):first.index("## (c)")]
    assert "| lift_sugarl | 2 | 2200 (800) | 5.08 [4.95, 5.23] / " in lift
    shutil.rmtree(tmp_path / "runs")
    _look(tmp_path, learned=(0.8, 0.7, 0.9), random=(0.2, 0.1, 0.3))      # section (a) rerun, (b) not here
    second = write(tmp_path / "runs", doc).read_text()
    assert "| learned | look_away | 0.80 [0.70, 0.90] |" in second and "0.62 [0.50, 0.70]" not in second
    assert second[second.index("## (b)"):second.index("## (c)")] == lift
    shutil.rmtree(tmp_path / "runs" / "look")                               # nothing here: the document stays
    assert write(tmp_path / "runs", doc).read_text() == second


def _atari_run(runs, game: str, fovea: int, method: str, seed: int, profile: str, evaluation: dict) -> None:
    from sim_bridge.backends import atari_runs as atari

    run = atari.run_dir(runs / "atari", game, fovea, 0, method, seed, profile)
    run.mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"env": {"fovea": fovea, "periphery": 0}, "steps": 100, "profile": profile,
                                                 "agent": {"learning_starts": 8, "eps_steps": 10}}))
    (run / "eval.json").write_text(json.dumps({"returns": [1.0], "lengths": [50], "option_frequencies": [1 / 16] * 16,
                                               "option_kl_from_uniform": 0.0, **evaluation}))


def test_section_d_regenerates_the_settings_whose_runs_are_here_and_keeps_the_others_tables(tmp_path):
    """The Atari section, per setting: a table whose runs are gone stays as generated, the settings run now
    are regenerated beside it, and the look diagnostic's runs are in its own table, not among the scores."""
    doc = tmp_path / "docs" / "results.md"
    for seed in (0, 1):
        _atari_run(tmp_path / "runs", "boxing", 50, "sugarl", seed, "ours",
                   {"mean_return": 3.0 + seed, "object_in_view": {"player": 0.25 + 0.5 * seed, "opponent": 0.1}})
    first = write(tmp_path / "runs" / "results", doc).read_text()
    assert "### fovea50: boxing, fovea 50, no periphery, SUGARL-DQN" in first and "| sugarl | 3.5 (3.0, 4.0) |" in first
    assert "in view: player/ball/opponent" in first and "| 0.50/-/0.10 |" in first, "the runs' shares of steps in view"
    shutil.rmtree(tmp_path / "runs" / "atari")
    share = [{"player": 0.5, "opponent": 0.2}]
    for seed in (0, 1):
        _atari_run(tmp_path / "runs", "boxing", 30, "look", seed, "paper", {
            "mean_return": -5.0, "object_in_view": share[0], "object_in_view_per_game": share,
            "object_in_view_best_per_game": [{"player": 1.0, "opponent": 1.0}],
            "random_view": {"object_in_view_per_game": [{"player": 0.2, "opponent": 0.2}]}})
    second = write(tmp_path / "runs" / "results", doc).read_text()
    section = second[second.index("## (d)"):]
    assert "| sugarl | 3.5 (3.0, 4.0) |" in section, "the fovea 50 table, whose runs are gone, is kept"
    assert "### Learning to look, fovea30_paper" in section and "| boxing | 2 | 100 | 0.50 [0.50, 0.50] (0.50, 0.50) |" in section
    assert "| look |" not in section, "a diagnostic that plays random game actions is not scored"
    assert json.loads((tmp_path / "docs" / "results" / "atari" / "summary.json").read_text())["fovea50"]["sugarl"]["runs"] == 2
    shutil.rmtree(tmp_path / "runs" / "atari")
    assert write(tmp_path / "runs" / "results", doc).read_text() == second


def test_section_d_knows_each_table_by_its_setting_not_its_games(tmp_path):
    """Two settings of the same games and fovea (the two profiles) keep a table each; a setting that gains a
    game replaces its own table; a table generated before headings named the setting is replaced by its own."""
    doc = tmp_path / "docs" / "results.md"
    for profile, score in (("ours", 3.0), ("paper", 5.0)):
        _atari_run(tmp_path / "runs", "boxing", 30, "sugarl", 0, profile, {"mean_return": score})
    text = write(tmp_path / "runs" / "results", doc).read_text()
    assert "### fovea30: boxing" in text and "### fovea30_paper: boxing" in text
    shutil.rmtree(tmp_path / "runs" / "atari" / "boxing" / "fovea30_paper")
    _atari_run(tmp_path / "runs", "pong", 30, "sugarl", 0, "ours", {"mean_return": -20.0})
    text = write(tmp_path / "runs" / "results", doc).read_text()
    section = text[text.index("## (d)"):]
    assert section.count("### fovea30: ") == 1 and "### fovea30: boxing, pong" in section, "its own table, replaced"
    assert "| sugarl | 5.0 (5.0) |" in section, "the paper profile's, whose runs are gone, kept"
    # a heading of an older generation (no setting id): the same setting regenerated replaces it
    doc.write_text(text.replace("### fovea30: boxing, pong, fovea 30", "### boxing, pong, fovea 30"))
    again = write(tmp_path / "runs" / "results", doc).read_text()
    assert again == text
