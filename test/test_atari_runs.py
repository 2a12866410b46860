"""`sugarl-atari` end to end: train, evaluate and summarise each method with its views (a few hundred
steps of Boxing), and a single-policy checkpoint evaluated with its own view."""
from __future__ import annotations

import csv
import json
import re
import math

import numpy as np
import pytest

from pathlib import Path

from sim_bridge.atari_env import AtariConfig
from sugarl_ros.core.agents.dqn import SugarlDqnAgent, load_dqn
from sugarl_ros.core.config import DqnConfig

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_sugarl_atari_trains_evaluates_and_summarises_each_method_with_its_views(tmp_path, capsys):
    """The CLI end to end on Boxing, a few hundred steps per method: the files a user reads, the baselines'
    views as evaluated (raster: every cell alike; static: one place) and the IQM as normalised by hand."""
    from sim_bridge.backends import atari_runs as atari

    out = tmp_path / "atari"
    for method in ("sugarl", "raster", "static_upper_left", "look"):
        assert atari.main(["train", "--game", "boxing", "--method", method, "--steps", "300", "--eval-episodes", "1",
                           "--out", str(out), "--quiet"]) == 0
    runs = {m: out / "boxing" / "fovea50" / m / "seed_0" for m in ("sugarl", "raster", "static_upper_left")}
    for method, path in runs.items():
        assert {"config.json", "episodes.csv", "updates.csv", "agent.pt", "eval.json", "seen.npy"} <= {p.name for p in path.iterdir()}
    config = json.loads((runs["sugarl"] / "config.json").read_text())
    assert config["agent"]["learning_starts"] == 24 and config["agent"]["eps_steps"] == 30 and config["beta"] == pytest.approx(0.08)
    updates = (runs["sugarl"] / "updates.csv").read_text().splitlines()
    assert "inverse_heldout_error" in updates[0] and "td_loss" in updates[0]
    evals = {m: json.loads((p / "eval.json").read_text()) for m, p in runs.items()}
    look = json.loads((out / "boxing" / "fovea50" / "look" / "seed_0" / "eval.json").read_text())
    for view in (look, look["random_view"]):   # the diagnostic's views: what they showed, and the best cell's
        assert len(view["object_in_view_per_game"]) == 1 and view["object_in_view_best_per_game"][0]["player"] == 1.0
        assert 0 <= view["object_in_view_per_game"][0]["player"] <= 1 and set(view["object_in_view"]) == {"player", "opponent"}
    assert look["option_kl_from_uniform"] != look["random_view"]["option_kl_from_uniform"]
    # the random view plays the same random game actions: the same game, frame for frame (the best cell's shares)
    assert look["random_view"]["lengths"] == look["lengths"] and look["random_view"]["returns"] == look["returns"]
    assert look["random_view"]["object_in_view_best_per_game"] == look["object_in_view_best_per_game"]
    assert look["train_wall_s"] > 0 and look["resumed"] is False
    probe = look["inverse_p_action"]   # what the inverse model reads on the evaluation's (unseen) steps
    assert probe["steps_in_view"] + probe["steps_not_in_view"] == look["lengths"][0] - 1 and probe["chance"] == pytest.approx(1 / 18)
    assert 0 < probe["player_in_view"] < 1 and 0 < probe["player_not_in_view"] < 1 and "inverse_p_action" not in look["random_view"]
    assert evals["sugarl"]["lengths"][0] > 1000   # a whole game of Boxing (2 minutes of play)
    raster = evals["raster"]
    assert max(raster["option_frequencies"]) - min(raster["option_frequencies"]) <= 1 / raster["lengths"][0] + 1e-9
    static = evals["static_upper_left"]
    assert static["option_kl_from_uniform"] == pytest.approx(math.log(9))   # always "stay"
    seen = np.load(runs["static_upper_left"] / "seen.npy")
    assert seen[:50, :50].min() == seen.max() == static["lengths"][0] + 1 and seen[50:].sum() == seen[:, 50:].sum() == 0
    capsys.readouterr()
    table = atari.summary(out)
    row = table["fovea50"]["raster"]
    assert row["human_normalised_iqm"] == pytest.approx((raster["mean_return"] - 0.1) / 12.0)
    assert "| raster |" in (out / "summary.md").read_text()
    assert (out / "boxing" / "fovea50" / "gaze.png").stat().st_size > 10_000
    # docs/results.md's section (d) is generated from the same files
    from sugarl_ros.tools.results import atari_section

    (tmp_path / "results").mkdir()
    lines: list[str] = []
    atari_section(lines, tmp_path / "results", tmp_path / "docs" / "results.md")
    text = "\n".join(lines)
    assert f"| raster | {raster['mean_return']:.1f} ({raster['mean_return']:.1f}) |" in text
    assert "300 agent steps a run (the paper: 1,000,000), learning from step 24" in text
    assert "Best human-normalised IQM" in text and "With 1 seed a method" in text
    assert next(line for line in lines if line.startswith("| raster |")).endswith("| - |"), "no game ended in 300 steps"
    # the training episode length column: each seed's episodes in its last 20% of steps, then over the seeds
    from sugarl_ros.tools.results import episode_length

    for seed, rows in ((0, [(10, 10), (50, 40), (90, 40), (100, 10)]), (1, [(100, 100), (240, 40), (250, 10)]),
                       (2, [(10, 500)])):   # seed 2 unfinished (no eval.json): not in the column, as not in the scores
        (tmp_path / "lengths" / f"seed_{seed}").mkdir(parents=True)
        with (tmp_path / "lengths" / f"seed_{seed}" / "episodes.csv").open("w", newline="") as f:
            csv.writer(f).writerows([("step", "return", "length")] + [(step, 0.0, n) for step, n in rows])
        if seed < 2:
            (tmp_path / "lengths" / f"seed_{seed}" / "eval.json").write_text("{}")
    assert episode_length(tmp_path / "lengths") == f"{np.mean([(40 + 10) / 2, (40 + 10) / 2]):.1f}"
    assert (tmp_path / "docs" / "results" / "atari" / "boxing_fovea50_gaze.png").exists()
    # --resume continues the checkpoint (a kill loses at most --checkpoint-every steps); a rerun is a fresh run
    run = ["train", "--game", "boxing", "--method", "sugarl", "--eval-episodes", "1", "--out", str(out), "--quiet"]
    capsys.readouterr()
    assert atari.main(run + ["--steps", "400", "--resume"]) == 0
    said = capsys.readouterr().out
    assert "the replay refills with 24 steps first" in said   # learning_starts, as a fresh run
    assert "its budget changes from 300 to 400 agent steps" in said
    assert load_dqn(runs["sugarl"] / "agent.pt").step == 400
    assert json.loads((runs["sugarl"] / "config.json").read_text()) == {**config, "steps": 400}   # its own schedule
    assert load_dqn(runs["sugarl"] / "agent.pt").cfg.learning_starts == 24
    rows = (runs["sugarl"] / "updates.csv").read_text().splitlines()
    assert rows[0] == updates[0] and [int(r.split(",")[0]) for r in rows[1:]] == [300, 400]   # logged on, once each
    assert atari.main(run + ["--steps", "100"]) == 0
    assert (out / "boxing" / "fovea50" / "sugarl" / "seed_0.1" / "agent.pt").exists()   # the previous run, set aside
    assert [d.name for d in atari.seed_dirs(out / "boxing" / "fovea50" / "sugarl")] == ["seed_0"], "and not a run of its own"
    assert load_dqn(runs["sugarl"] / "agent.pt").step == 100
    assert atari.main(["train", "--game", "boxen", "--steps", "10", "--out", str(out)]) == 2
    assert "unknown Atari game 'boxen'" in capsys.readouterr().err


@pytest.mark.slow
def test_sugarl_atari_trains_sugarl_sac_in_a_setting_of_its_own_with_its_own_schedule_and_metrics(tmp_path, capsys):
    """--agent-family sac: SUGARL-SAC's schedule scaled from its 20k of 1M, its update metrics logged, its
    checkpoint resumed and evaluated, its runs apart from SUGARL-DQN's; SUGARL-DQN's own options refused."""
    from sim_bridge.backends import atari_runs as atari
    from sugarl_ros.core.agents.sac import SugarlSacAgent
    from sugarl_ros.core.config import SacConfig

    out = tmp_path / "atari"
    run = ["train", "--game", "boxing", "--agent-family", "sac", "--eval-episodes", "1", "--out", str(out), "--quiet"]
    assert atari.main(run + ["--steps", "400"]) == 0
    path = out / "boxing" / "fovea50_sac" / "sugarl" / "seed_0"
    config = json.loads((path / "config.json").read_text())
    assert config["agent_family"] == "sac" and config["agent"]["learning_starts"] == 8 and "eps_steps" not in config["agent"]
    header, *rows = (path / "updates.csv").read_text().splitlines()
    assert header.split(",")[:4] == ["step", "q_loss", "q", "target"] and "alpha_motor" in header and "epsilon" not in header
    assert rows and float(rows[-1].split(",")[header.split(",").index("alpha_motor")]) == pytest.approx(0.2)
    agent = SugarlSacAgent.load(path / "agent.pt")
    assert agent.step == 400 and agent.updates > 0
    assert json.loads((path / "eval.json").read_text())["lengths"][0] > 1000   # a whole game
    capsys.readouterr()
    assert atari.main(run + ["--steps", "500", "--resume"]) == 0
    assert "the replay refills with 8 steps first" in capsys.readouterr().out
    assert SugarlSacAgent.load(path / "agent.pt").step == 500
    assert atari.summary(out)["fovea50_sac"]["sugarl"]["runs"] == 1
    from sugarl_ros.tools.results import atari_section   # docs/results.md's section (d) names the family's schedule

    (tmp_path / "results").mkdir()
    lines: list[str] = []
    atari_section(lines, tmp_path / "results", tmp_path / "docs" / "results.md")
    assert "### fovea50_sac: boxing, fovea 50, no periphery, SUGARL-SAC" in lines, lines[:6]
    assert any("learning from step 8 (SUGARL-SAC explores by sampling its actor)" in line for line in lines)
    # the paper profile's switches where SUGARL-SAC has the field; SUGARL-DQN's options refused, by name
    _, paper = atari.configs("sugarl", "boxing", 30, 0, 1000, None, None, profile="paper", agent_family="sac")
    assert isinstance(paper, SacConfig) and (paper.pvm_mode, paper.frame_stack, paper.sugarl_heldout) == ("max", 3, False)
    for method, eps, message in (("single", None, "baseline of SUGARL-DQN only"), ("sugarl", 10, "no epsilon schedule")):
        with pytest.raises(ValueError, match=message):
            atari.configs(method, "boxing", 30, 0, 1000, None, eps, agent_family="sac")
    with pytest.raises(SystemExit):   # SUGARL-DrQ does not play Atari
        atari.main(["train", "--agent-family", "drq", "--steps", "10", "--out", str(out)])
    assert "invalid choice: 'drq'" in capsys.readouterr().err


@pytest.mark.slow
def test_a_single_policy_checkpoint_is_evaluated_with_its_own_view_only(tmp_path, capsys):
    """Its one head picks the view with the action: the scripted views have no motor policy to pair with."""
    from sim_bridge.backends import atari_runs as atari

    for seed in (0, 1):   # two runs
        SugarlDqnAgent(18, AtariConfig().grid, 1, DqnConfig(single_policy=True, bf16=False), "boxing", seed=seed).save(
            tmp_path / f"agent_{seed}.pt")
    report = atari.evaluate_checkpoints([tmp_path / "agent_0.pt", tmp_path / "agent_1.pt"], tmp_path / "eval", episodes=2)
    assert report["views"] == ["learned"] and list(report["results"]) == ["learned"]
    assert "single-policy checkpoint: only its own view" in capsys.readouterr().out
    # the IQM and its CI are over the runs (the checkpoints), each scored by its games' mean
    row = report["results"]["learned"]
    assert np.array(row["returns"]).shape == (2, 2)
    scores = sorted((np.mean(r) - 0.1) / 12.0 for r in row["returns"])
    assert row["runs"] == 2 and row["human_normalised_iqm"] == pytest.approx(np.mean(scores))
    assert scores[0] - 1e-9 <= row["ci95"][0] <= row["ci95"][1] <= scores[1] + 1e-9
    assert (tmp_path / "eval" / "metrics.json").exists() and (tmp_path / "eval" / "gaze.png").exists()


def test_the_paper_profile_sets_each_switch_of_the_readme_table_and_its_runs_go_apart():
    from sim_bridge.backends import atari_runs as atari
    from sugarl_ros.core.backends.atari import PAPER, switches_table

    assert switches_table() in (ROOT / "README.md").read_text(), "README's table of the switches is generated"
    ours = atari.configs("sugarl", "boxing", 30, 0, 1000, None, None)
    paper = atari.configs("sugarl", "boxing", 30, 0, 1000, None, None, profile="paper")
    for switch in PAPER:
        config = {"atari": 0, "dqn": 1}[switch.settings]
        assert getattr(paper[config], switch.name) == switch.paper != getattr(ours[config], switch.name), switch
    assert paper[0].grid.start().tolist() == [0, 0] and paper[0].image_channels == 4
    relative = atari.configs("sugarl", "boxing", 30, 0, 1000, None, None, "paper", "relative")[0]
    assert relative.grid.options == 5 and atari.configs("raster", "boxing", 30, 0, 1000, None, None, "paper",
                                                        "relative")[0].sensory_mode == "absolute"
    assert atari.run_dir(ROOT, "boxing", 30, 0, "sugarl", 0, "paper", "relative").parts[-3] == "fovea30_relative_paper"
    env, agent = atari.configs("dqn_full", "boxing", 30, 0, 1000, None, None, profile="paper")
    assert (env.fovea, env.frame_history, agent.frame_stack) == (84, 4, 1), "Nature DQN on the 4-frame stack"
    assert atari.run_dir(ROOT, "boxing", 30, 0, "sugarl", 2, "paper").parts[-3:] == ("fovea30_paper", "sugarl", "seed_2")
    env, agent = atari.configs("single", "boxing", 30, 0, 1000, None, None, profile="paper")
    assert agent.single_policy and env.grid.options == 4 and env.grid.mode == "relative", "the reference's 4 moves"
    assert env.grid.apply([0, 0], 1).tolist() == [18, 0] and env.grid.apply([0, 0], 3).tolist() == [0, 18]
    _, look = atari.configs("look", "boxing", 30, 0, 1000, None, None)   # learning to look: r_sugarl alone
    assert (look.motor_policy, look.env_reward_weight, look.uses_sugarl) == ("random", 0.0, True)
    env, agent = atari.configs("periphery", "boxing", 30, 0, 1000, None, None)   # the periphery-only baseline
    assert (env.fovea, env.periphery, agent.uses_sugarl) == (0, 20, False)
    from sim_bridge.atari_env import ActiveAtariEnv
    from sugarl_ros.core.fovea import upsample

    game = ActiveAtariEnv(env, seed=0)
    obs, _ = game.reset(seed=0)
    assert obs["fovea"].size == 0 and (game.canvas(obs) == upsample(obs["periphery"], 84)).all()
    with pytest.raises(ValueError, match="fovea 0 \\(no crop\\) needs a periphery"):
        AtariConfig(fovea=0)
    with pytest.raises(ValueError, match="unknown profile 'papers'"):
        atari.configs("sugarl", "boxing", 30, 0, 1000, None, None, profile="papers")



def test_summary_normalises_by_the_dqn_full_runs_of_the_same_budget_and_names_a_game_it_cannot(tmp_path):
    """The paper's normalisation: per game (score - random) / (dqn_full - random), dqn_full the IQM over its runs;
    a game whose dqn_full is no better than random is left out and named; human-normalised beside it."""
    from sim_bridge.backends import atari_runs as atari

    returns = {("boxing", "sugarl"): (20.0, 40.0), ("boxing", "dqn_full"): (10.1, 30.1, 50.1, 100.1, 400.1),
               ("pong", "sugarl"): (-20.0, -19.0), ("pong", "dqn_full"): (-21.0, -20.8, -20.9)}
    for (game, method), values in returns.items():
        for seed, value in enumerate(values):
            run = atari.run_dir(tmp_path, game, 30, 0, method, seed)
            run.mkdir(parents=True)
            (run / "eval.json").write_text(json.dumps({"mean_return": value, "returns": [value], "lengths": [100],
                                                       "option_frequencies": [1 / 16] * 16, "option_kl_from_uniform": 0.0}))
    table = atari.summary(tmp_path, echo=False)["fovea30"]
    sugarl = table["sugarl"]
    # boxing: random 0.1, dqn_full's IQM over its 5 runs the mean of the middle three, 60.1 (mean 118.1,
    # median 50.1); pong's dqn_full (-20.9) is below random (-20.7)
    assert sugarl["dqn_games"] == ["boxing"] and set(sugarl["dqn_missing"]) == {"pong"}
    assert sugarl["dqn_normalised_iqm"] == pytest.approx(np.mean([(20.0 - 0.1) / 60.0, (40.0 - 0.1) / 60.0]))
    human = sorted([(20.0 - 0.1) / 12.0, (40.0 - 0.1) / 12.0, (-20.0 + 20.7) / 35.3, (-19.0 + 20.7) / 35.3])
    assert sugarl["human_normalised_iqm"] == pytest.approx(np.mean(human[1:3]))   # runs x games: the middle half
    text = (tmp_path / "summary.md").read_text()
    assert "No DQN-full normaliser for pong: dqn_full -20.9 <= random -20.7." in text
    assert "| IQM (DQN-full-norm.) | IQM (human-norm.) |" in text
    # the look diagnostic's runs in the same setting (another budget, and a game of their own) change no score
    for game in ("boxing", "breakout"):
        run = atari.run_dir(tmp_path, game, 30, 0, "look", 0)
        run.mkdir(parents=True)
        (run / "config.json").write_text(json.dumps({"steps": 777}))
        (run / "eval.json").write_text(json.dumps({"mean_return": -3.0, "returns": [-3.0], "lengths": [100],
                                                   "option_frequencies": [1 / 16] * 16, "option_kl_from_uniform": 0.0}))
    again = atari.summary(tmp_path, echo=False)["fovea30"]
    assert again == table and set(again["sugarl"]["games"]) == {"boxing", "pong"} and "look" not in again
    # runs of another budget beside them: no normaliser for that game, named
    (atari.run_dir(tmp_path, "boxing", 30, 0, "sugarl", 0) / "config.json").write_text(json.dumps({"steps": 5000}))
    table = atari.summary(tmp_path, echo=False)["fovea30"]
    assert "dqn_games" not in table["sugarl"] and "several budgets" in table["sugarl"]["dqn_missing"]["boxing"]


def test_the_look_diagnostic_compares_the_learned_crop_with_a_random_view_and_the_oracle_per_game(tmp_path):
    """The 2D learning-to-look table: per game, the player's in-view share through the learned crop, the random
    view and the oracle's best cell (each evaluation game a sample, the CI stratified by seed), and the goal:
    >= 2 x random and >= random + (oracle - random) / 2; a seed evaluated before the random view is named."""
    from sim_bridge.backends import atari_runs as atari
    from sugarl_ros.core.stats import iqm, iqm_ci

    shares = {"boxing": ([[0.9, 0.8], [0.7, 0.6], [0.95, 0.85]], 0.2, 1.0),
              "pong": ([[0.3, 0.3], [0.4, 0.2], [0.3, 0.35]], 0.2, 1.0),       # below 2 x random (0.4) and halfway (0.6)
              "breakout": ([[0.5, 0.5], [0.45, 0.55], [0.5, 0.5]], 0.2, 1.0),  # above 2 x random, below halfway
              "seaquest": ([[0.7, 0.7], [0.75, 0.65], [0.7, 0.7]], 0.4, 0.6)}  # above halfway (0.5), below 2 x random
    for game, (learned, random, oracle) in shares.items():
        for seed, games in enumerate(learned):
            run = atari.run_dir(tmp_path, game, 30, 0, "look", seed, "paper")
            run.mkdir(parents=True)
            (run / "config.json").write_text(json.dumps({"steps": 30000}))
            per_game = [{"player": v, "opponent": 0.5} for v in games]
            (run / "eval.json").write_text(json.dumps({
                "mean_return": 0.0, "returns": [0.0, 0.0], "lengths": [100, 100], "option_frequencies": [1 / 16] * 16,
                "option_kl_from_uniform": 0.1, "object_in_view": {"player": float(np.mean(games)), "opponent": 0.5},
                "object_in_view_per_game": per_game, "object_in_view_best_per_game": [{"player": oracle, "opponent": 1.0}] * 2,
                "random_view": {"object_in_view_per_game": [{"player": random, "opponent": 0.1}] * 2}, "train_wall_s": 600.0,
                "inverse_p_action": {"player_in_view": 0.3 + seed / 10, "player_not_in_view": 0.05, "chance": 0.05}}))
    old = atari.run_dir(tmp_path, "boxing", 30, 0, "look", 3, "paper")   # evaluated before the random view existed
    old.mkdir(parents=True)
    (old / "eval.json").write_text(json.dumps({"mean_return": 0.0, "returns": [0.0], "lengths": [100],
                                               "option_frequencies": [1 / 16] * 16, "option_kl_from_uniform": 0.1}))
    atari.summary(tmp_path, echo=False)
    goals = json.loads((tmp_path / "look.json").read_text())["fovea30_paper"]
    boxing, pong, breakout, seaquest = (goals[g] for g in ("boxing", "pong", "breakout", "seaquest"))
    assert boxing["learned"]["iqm"] == pytest.approx(iqm([0.9, 0.8, 0.7, 0.6, 0.95, 0.85]))
    assert boxing["learned"]["per_seed"] == pytest.approx([0.85, 0.65, 0.9])
    # the bootstrap resamples each seed's games apart (games x seeds), not the pooled games
    assert boxing["stratified"] and boxing["learned"]["ci95"] == pytest.approx(iqm_ci(np.array(shares["boxing"][0]).T)[1])
    assert boxing["learned"]["ci95"] != pytest.approx(iqm_ci([v for g in shares["boxing"][0] for v in g])[1])
    assert boxing["random view"]["iqm"] == pytest.approx(0.2) and boxing["oracle"]["iqm"] == pytest.approx(1.0)
    assert boxing["needed"] == pytest.approx(0.6) and boxing["met"]   # random + (1 - 0.2) / 2 > 2 x 0.2
    assert pong["learned"]["iqm"] == pytest.approx(0.3125) and not pong["met"]
    assert breakout["needed"] == pytest.approx(0.6) and breakout["learned"]["iqm"] > 0.4 and not breakout["met"]
    assert seaquest["needed"] == pytest.approx(0.8) and seaquest["learned"]["iqm"] > 0.5 and not seaquest["met"]
    assert boxing["learned"]["others"] == {"opponent": 0.5} and boxing["random view"]["others"] == {"opponent": pytest.approx(0.1)}
    assert boxing["seeds"] == [0, 1, 2] and boxing["skipped"] == [3] and boxing["steps"] == [30000]
    assert boxing["train_minutes"] == [10.0, 10.0, 10.0]
    text = (tmp_path / "summary.md").read_text()
    assert "### Learning to look, fovea30_paper" in text
    row = next(line for line in text.splitlines() if line.startswith("| pong |")).split(" | ")
    assert row[2] == "30,000" and row[7] == "no" and row[9] == "0.400 / 0.050 (0.050)" and row[10] == "10, 10, 10 |"
    assert "boxing: seeds 3 left out (their eval.json has no random view" in text
    assert "fovea30_paper" not in json.loads((tmp_path / "summary.json").read_text()), "look plays no scored game"


def test_sugarl_atari_sweep_is_sugarl_sweep_of_the_atari_suite_and_says_what_each_trial_needs(tmp_path, capsys):
    """`sugarl-atari sweep` (DESIGN.md's name) is `sugarl-sweep --suite atari`: a finished run of the trial's own
    config is kept, one with a checkpoint beside its record resumes, the others start (test_sweep.py runs one on Ray)."""
    from sim_bridge.backends import atari_runs as atari
    from sugarl_ros.tools import atari as command
    from sugarl_ros.tools import sweep

    grid = ["--games", "pong", "boxing", "--methods", "look", "--seeds", "0", "1", "--fovea", "30", "--profile", "paper",
            "--steps", "1000", "--storage", str(tmp_path)]
    trials = {t.key: t for t in atari.sweep_trials(sweep.parse(["--suite", "atari", *grid]), tmp_path, 1)}
    done, stopped = trials["pong/fovea30_paper/look/seed_0"], trials["pong/fovea30_paper/look/seed_1"]
    done.run_dir.mkdir(parents=True)
    (done.run_dir / "config.json").write_text(json.dumps(done.config))
    (done.run_dir / "eval.json").write_text(json.dumps({"train_wall_s": 60.0}))
    stopped.run_dir.mkdir(parents=True)   # a run cut after a checkpoint: its record (written first) and the checkpoint
    (stopped.run_dir / "config.json").write_text(json.dumps(stopped.config))
    (stopped.run_dir / "agent.pt").write_bytes(b"")
    assert command.main(["sweep", *grid, "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"pong/fovea30_paper/look/seed_0 +done", out) and re.search(r"pong/fovea30_paper/look/seed_1 +resume", out)
    assert re.search(r"boxing/fovea30_paper/look/seed_0 +new", out) and "4 trials; to run: 3" in out
