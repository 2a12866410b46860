"""sugarl-sweep: which trials a grid still needs (pure), and a tiny Atari sweep on a local Ray of 2 CPUs that runs
every trial once, survives a killed worker, reports a failing trial while the rest finish, runs nothing the second
time, and summarises what finished as a hand computation does; and a tiny robosuite sweep of a launch config
over 2 seeds, each trial in a ROS domain of its own, pooled as by hand."""
from __future__ import annotations

import json
import os
import re
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from sugarl_ros.core.sweep import Trial, differences, estimates, plain, state, trial_env

pytestmark = pytest.mark.xdist_group("ray")   # one local Ray for the module's tests (make test's loadgroup)


def _trial(tmp_path: Path, key: str = "g/s/m/seed_0", **config) -> Trial:
    return Trial(key=key, run_dir=tmp_path / key, command=("true",), config={"steps": 100, "agent": {"lr": 1e-4}, **config},
                 steps=100, kind="s/m")


def test_a_trial_is_done_only_with_its_eval_and_its_own_config_and_a_differing_run_is_named_not_reused(tmp_path):
    t = _trial(tmp_path)
    assert state(t) == ("new", "")
    t.run_dir.mkdir(parents=True)
    (t.run_dir / "config.json").write_text(json.dumps(t.config))
    (t.run_dir / "agent.pt").write_bytes(b"x")
    assert state(t)[0] == "resume"
    (t.run_dir / "eval.json").write_text(json.dumps({"train_wall_s": 50.0}))
    assert state(t)[0] == "done"
    (t.run_dir / "config.json").write_text(json.dumps({"steps": 200, "agent": {"lr": 1e-4, "bf16": True}}))
    kind, why = state(t)
    assert kind == "mismatch" and "steps 200 (asked 100)" in why and "agent.bf16 True (not asked)" in why
    assert differences({"a": [1, 2], "b": 0.1}, plain({"a": (1, 2), "b": 0.1})) == [], "as JSON records it"
    # a record written before a field existed: what it meant then counts, not that the key is missing
    assert differences({"agent": {}}, {"agent": {"frames": "pair"}}, implied={"agent.frames": "pair"}) == []
    assert differences({"agent": {}}, {"agent": {"frames": "difference"}}, implied={"agent.frames": "pair"}) == \
        ["agent.frames 'pair' (asked 'difference')"]
    # the cost of a trial: the finished ones of its kind, per step, times its steps
    (t.run_dir / "config.json").write_text(json.dumps(t.config))
    other = Trial(key="g/s/m/seed_1", run_dir=tmp_path / "g/s/m/seed_1", command=("true",), config={}, steps=300, kind="s/m")
    assert estimates([t, other]) == {t.key: 50.0, other.key: 150.0}
    env = trial_env({"PATH": "/bin"}, 2, ros_domain=17)
    assert env["OMP_NUM_THREADS"] == "2" and env["ROS_DOMAIN_ID"] == "17" and env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert "ROS_DOMAIN_ID" not in trial_env({}, 1)


def test_a_sweep_file_gives_the_options_the_command_line_changes_and_a_bad_key_is_named(tmp_path):
    from sugarl_ros.tools import sweep

    grid = tmp_path / "grid.yaml"
    grid.write_text("suite: atari\ngames: [boxing, pong]\nfovea: [20, 30]\nseeds: [0]\nsteps: 1000\nprofile: paper\n")
    args = sweep.parse(["--config", str(grid), "--seeds", "3", "4"])
    assert (args.games, args.fovea, args.seeds, args.steps, args.profile) == (["boxing", "pong"], [20, 30], [3, 4], 1000, "paper")
    trials = sweep.backends.suite("atari").sweep_trials(args, tmp_path / "runs", 1)
    assert len(trials) == 2 * 2 * 2 and trials[0].key == "boxing/fovea20_paper/sugarl/seed_3"
    grid.write_text("suite: atari\ngamez: [boxing]\n")
    with pytest.raises(ValueError, match="unknown keys \\['gamez'\\]"):
        sweep.parse(["--config", str(grid)])
    grid.write_text("suite: atari\ngames: boxing\nfovea: 30\n")   # one value for a list: a list of one
    assert (sweep.parse(["--config", str(grid)]).games, sweep.parse(["--config", str(grid)]).fovea) == (["boxing"], [30])
    grid.write_text("suite: atari\nmethods: [sugarl, sugarll]\n")   # the file's values meet argparse's checks
    with pytest.raises(ValueError, match="--config"):
        sweep.parse(["--config", str(grid)])
    with pytest.raises(ValueError, match="unknown games \\['boxng'\\]"):
        sweep.backends.suite("atari").sweep_trials(sweep.parse(["--suite", "atari", "--games", "boxng"]), tmp_path, 1)
    assert sweep.main(["--suite", "atari", "--games", "boxing", "--methods", "single", "--agent-family", "sac",
                       "--storage", str(tmp_path / "bad"), "--dry-run"]) == 2, "every point is checked before any runs"


def test_the_paper_grid_file_lists_the_papers_26_games_three_foveae_and_five_seeds(tmp_path, capsys):
    from sim_bridge.backends.atari_runs import REFERENCE_SCORES
    from sugarl_ros.tools import sweep

    config = Path(__file__).resolve().parents[1] / "configs" / "sweeps" / "atari_paper.yaml"
    args = sweep.parse(["--config", str(config), "--storage", str(tmp_path)])
    assert sorted(args.games) == sorted(REFERENCE_SCORES) and len(args.games) == 26
    assert (args.fovea, args.seeds, args.steps, args.profile) == ([20, 30, 50], [0, 1, 2, 3, 4], 1_000_000, "paper")
    assert sweep.main(["--config", str(config), "--storage", str(tmp_path), "--dry-run"]) == 0
    assert f"{26 * len(args.methods) * 3 * 5} trials" in capsys.readouterr().out


def test_the_robosuite_grid_file_runs_the_papers_lift_config_for_three_seeds_with_30_evaluations(tmp_path, capsys, monkeypatch):
    from sugarl_ros.tools import sweep

    root = Path(__file__).resolve().parents[1]
    monkeypatch.chdir(root)   # the file names its launch config from the checkout's root
    args = sweep.parse(["--config", "configs/sweeps/robosuite_lift.yaml", "--storage", str(tmp_path)])
    trials = sweep.backends.suite("robosuite").sweep_trials(args, tmp_path, args.cpus_per_trial)
    assert [t.key for t in trials] == [f"paper_lift/seed_{s}" for s in (0, 1, 2)] and args.gpus_per_trial == 1
    assert all(t.steps == 46_000 and t.config["eval"] == {"episodes": 10, "horizon": 500, "look_away_deg": 60.0}
               for t in trials)
    assert trials[1].command[trials[1].command.index("--seeds") + 1] == "1"
    assert sweep.main(["--config", "configs/sweeps/robosuite_lift.yaml", "--storage", str(tmp_path), "--dry-run"]) == 0
    assert "3 trials; to run: 3" in capsys.readouterr().out
    assert sweep.main(["--suite", "robosuite", "--configs", "configs/atari_boxing.yaml", "--storage", str(tmp_path)]) == 2
    assert "configs/atari_boxing.yaml runs backend atari" in capsys.readouterr().err


def test_a_checkpoint_without_its_record_is_never_continued_and_nan_equals_nan(tmp_path):
    t = _trial(tmp_path)
    t.run_dir.mkdir(parents=True)
    (t.run_dir / "agent.pt").write_bytes(b"a run from elsewhere")
    kind, why = state(t)
    assert kind == "mismatch" and "without its record" in why
    assert differences({"x": float("nan")}, {"x": float("nan")}) == [] and differences({"x": 1.0}, {"x": float("nan")})


def test_a_grid_that_names_a_trial_twice_is_refused_and_storage_is_made_absolute(tmp_path, capsys, monkeypatch):
    from sugarl_ros.tools import sweep

    monkeypatch.chdir(tmp_path)
    assert sweep.parse(["--suite", "atari", "--storage", "here"]).storage == tmp_path / "here"
    assert sweep.main(["--suite", "atari", "--games", "boxing", "--seeds", "0", "0", "--dry-run"]) == 2
    assert "gives trial boxing/fovea50/sugarl/seed_0 twice" in capsys.readouterr().err
    grid = tmp_path / "grid.yaml"   # a mapping of overrides, and an empty list: no option
    grid.write_text("suite: robosuite\nconfigs: [configs/look.yaml]\nset: {shared.gamma: 0.9}\nseeds: []\n")
    args = sweep.parse(["--config", str(grid)])
    assert args.set == ["shared.gamma=0.9"] and args.seeds == [0, 1, 2]


def test_an_experiment_resumes_only_what_it_was_asked(tmp_path):
    from sugarl_ros.core.launch_config import ConfigError, experiment_record
    from sugarl_ros.tools.experiment import check_same_experiment

    config = Path(__file__).resolve().parents[1] / "configs" / "look.yaml"
    (tmp_path / "config.json").write_text(json.dumps(experiment_record(config, {}, [0], 3, 200, 60.0)))
    check_same_experiment(tmp_path, experiment_record(config, {}, [0, 1], 3, 200, 60.0))   # more seeds: the same
    with pytest.raises(ConfigError, match="ran another config .*launch.shared.gamma"):
        check_same_experiment(tmp_path, experiment_record(config, {"shared.gamma": "0.9"}, [0], 3, 200, 60.0))


def test_a_launch_config_trial_runs_in_a_ros_domain_of_its_own_on_localhost_with_its_threads(tmp_path):
    import sys

    from sugarl_ros.tools import sweep

    show = "import os; print('env', *(os.environ.get(k) for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'OMP_NUM_THREADS')))"
    trials = [Trial(key=f"cfg/seed_{s}", run_dir=tmp_path / f"cfg/seed_{s}", command=(sys.executable, "-c", show), config={},
                    steps=1, kind="cfg", ros=True) for s in (0, 1)]
    assert [sweep.run_trial(t, 3, "test") for t in trials] == [{"code": 0, "resumed": False}] * 2
    said = [sweep.log_path(t).read_text().split("env ")[1].split() for t in trials]
    assert all(s[1:] == ["LOCALHOST", "3"] for s in said) and all(s[0].isdigit() for s in said)
    assert sweep.attempts(trials[0], "test") == 1


def _train_process(run_dir: Path) -> int | None:
    """The pid of the train process writing `run_dir` (its command names the game, method, seed and storage)."""
    game, _, method, seed = run_dir.parts[-4:]
    want = ["--game", game, "--method", method, "--seed", seed.removeprefix("seed_"), "--out", str(run_dir.parents[3])]
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")
        except OSError:
            continue
        if "train" in argv and all(any(argv[i:i + 2] == want[j:j + 2] for i in range(len(argv))) for j in range(0, len(want), 2)):
            return int(pid)
    return None


def _process_with(*words: str) -> int | None:
    """The pid of a process whose command line holds every one of `words` (None: none)."""
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().decode()
        except OSError:
            continue
        if int(pid) != os.getpid() and all(w in argv for w in words):
            return int(pid)
    return None


def _parent(pid: int) -> int:
    status = Path(f"/proc/{pid}/status").read_text()
    return int(next(line.split()[1] for line in status.splitlines() if line.startswith("PPid:")))


@pytest.fixture(scope="module")
def local_ray():
    """One local Ray of 2 CPUs for the module (started here, so each sweep joins it)."""
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield
    ray.shutdown()


@pytest.mark.slow
def test_a_tiny_atari_sweep_runs_each_trial_once_through_a_killed_worker_and_a_failing_trial(tmp_path, local_ray, capsys):
    from sim_bridge.backends.atari_runs import REFERENCE_SCORES
    from sugarl_ros.tools import sweep

    storage = tmp_path / "atari"
    grid = ["--suite", "atari", "--games", "boxing", "breakout", "--methods", "random", "raster", "--seeds", "0", "1",
            "--fovea", "30", "--steps", "200", "--eval-episodes", "1", "--checkpoint-every", "100", "--storage", str(storage),
            "--memory-per-trial", "0.3"]
    trials = {t.key: t for t in sweep.backends.suite("atari").sweep_trials(sweep.parse(grid), storage, 1)}
    assert len(trials) == 8
    # a trial whose checkpoint is damaged: its own config, a checkpoint that does not load
    bad = trials["breakout/fovea30/raster/seed_1"]
    bad.run_dir.mkdir(parents=True)
    (bad.run_dir / "config.json").write_text(json.dumps(bad.config))
    (bad.run_dir / "agent.pt").write_bytes(b"not a checkpoint")
    # the worker of another is killed once its first checkpoint is written
    victim = trials["boxing/fovea30/random/seed_0"]
    killed = []

    def kill_its_worker() -> None:
        end = time.monotonic() + 300
        while time.monotonic() < end and not killed:
            pid = _train_process(victim.run_dir) if (victim.run_dir / "agent.pt").exists() else None
            if pid is not None:
                worker = _parent(pid)
                os.kill(worker, signal.SIGKILL)
                killed.append(worker)
            time.sleep(0.02)
    threading.Thread(target=kill_its_worker, daemon=True).start()
    assert sweep.main(grid) == 1, "a trial failed"
    out = capsys.readouterr().out
    report = json.loads((storage / "sweep.json").read_text())["trials"]
    assert killed, "the victim's worker was killed mid-run"
    assert {k: o["status"] for k, o in report.items()} == {k: "failed" if k == bad.key else "done" for k in trials}
    assert "agent.pt" in report[bad.key]["reason"] and bad.key in out, report[bad.key]
    assert report[victim.key]["attempts"] == 2 and report[victim.key]["reason"] == "resumed"
    log = sweep.log_path(victim).read_text()
    assert log.count(sweep.ATTEMPT) == 2 and "(resuming)" in log.split(sweep.ATTEMPT)[2]
    assert json.loads((victim.run_dir / "eval.json").read_text())["resumed"] is True
    assert sorted(p.name for p in victim.run_dir.parent.iterdir() if p.is_dir()) == ["seed_0", "seed_1"], "counted once"
    assert all(o["attempts"] == 1 for k, o in report.items() if k != victim.key)
    # the damaged run taken away, the same sweep runs that trial alone; once more, it runs nothing
    import shutil

    shutil.rmtree(bad.run_dir)
    assert sweep.main(grid) == 0
    report = json.loads((storage / "sweep.json").read_text())["trials"]
    assert [k for k, o in report.items() if o["status"] == "done"] == [bad.key]
    assert all(o["status"] == "kept" for k, o in report.items() if k != bad.key)
    stamps = {k: (t.run_dir / "eval.json").stat().st_mtime_ns for k, t in trials.items()}
    assert sweep.main(grid) == 0
    report = json.loads((storage / "sweep.json").read_text())["trials"]
    assert all(o["status"] == "kept" and o["attempts"] == 0 for o in report.values()), "a second identical sweep runs nothing"
    assert stamps == {k: (t.run_dir / "eval.json").stat().st_mtime_ns for k, t in trials.items()}
    # the summary: per method the IQM over runs x games of the human-normalised scores, as computed by hand
    summary = json.loads((storage / "summary.json").read_text())["fovea30"]
    for method in ("random", "raster"):
        scores = []
        for game in ("boxing", "breakout"):
            low, human = REFERENCE_SCORES[game]
            for seed in (0, 1):
                mean = np.mean(json.loads((storage / game / "fovea30" / method / f"seed_{seed}" / "eval.json").read_text())["returns"])
                scores.append((mean - low) / (human - low))
        middle = sorted(scores)[1:3]   # the IQM of 4 values: the mean of the middle two
        assert summary[method]["human_normalised_iqm"] == pytest.approx(np.mean(middle), abs=1e-9), method


@pytest.mark.slow
@pytest.mark.parametrize("stop", ["ctrl-c", "sigterm"])
def test_ctrl_c_stops_the_trials_with_their_checkpoints_saved_and_the_same_command_finishes_them(tmp_path, stop):
    """Ctrl-C at the terminal (SIGINT to the sweep's process group), or SIGTERM to the sweep alone, started as a
    background job (a cluster scheduler's stop: the trials hear of it from the sweep): the running trials save a checkpoint where they
    are and stop, the sweep says so in sweep.json and exits 130; the same command resumes them to the end."""
    import subprocess
    import sys

    from sugarl_ros.tools import sweep

    storage = tmp_path / "atari"
    seeds = ["0"] if stop == "ctrl-c" else ["0", "1"]   # SIGTERM: two trials at once, both stopped and resumed
    grid = ["--suite", "atari", "--games", "breakout", "--methods", "random", "--seeds", *seeds, "--fovea", "30",
            "--steps", "2000", "--eval-episodes", "1", "--checkpoint-every", "200", "--storage", str(storage),
            "--memory-per-trial", "0.3", "--num-cpus", str(len(seeds))]
    trials = sweep.backends.suite("atari").sweep_trials(sweep.parse(grid), storage, 1)
    # the SIGTERM case as a scheduler's background job: started with SIGINT ignored (as `sweep &` in a script),
    # which a local Ray's workers would inherit, and a worker ignoring SIGINT cannot be interrupted by a cancel
    background = ["bash", "-c", 'trap "" INT; exec "$0" "$@"'] if stop == "sigterm" else []
    proc = subprocess.Popen([*background, sys.executable, "-m", "sugarl_ros.tools.sweep", *grid], start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        end = time.monotonic() + 240
        while time.monotonic() < end and not all((t.run_dir / "agent.pt").exists() for t in trials):
            assert proc.poll() is None, proc.stdout.read()
            time.sleep(0.1)
        if stop == "ctrl-c":
            os.killpg(proc.pid, signal.SIGINT)
        else:
            os.kill(proc.pid, signal.SIGTERM)
        out, _ = proc.communicate(timeout=200)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, out
    report = json.loads((storage / "sweep.json").read_text())["trials"]
    assert {o["status"] for o in report.values()} == {"stopped"}, report
    for t in trials:
        assert "its checkpoint is saved" in sweep.log_path(t).read_text() and not (t.run_dir / "eval.json").exists()
    assert sweep.main(grid) == 0
    report = json.loads((storage / "sweep.json").read_text())["trials"]
    assert all(o["status"] == "done" and o["reason"] == "resumed" for o in report.values()), report


# a launch config at a test's size: 20-step Lift episodes at 48x48, 6 updates after 40 warm-up steps
TINY_LAUNCH = ["nodes.sim_bridge.parameters.horizon=40", "nodes.sim_bridge.parameters.image_width=48",
               "nodes.sim_bridge.parameters.image_height=48", "nodes.trainer.parameters.max_updates=6",
               "nodes.trainer.parameters.checkpoint_every=3", "nodes.trainer.parameters.watch_period=0.5",
               "shared.learning_starts=40", "shared.hidden_dim=32", "shared.batch_size=8", "shared.replay_size=200"]


@pytest.mark.slow
@pytest.mark.graph
def test_a_robosuite_sweep_runs_each_launch_config_seed_in_its_own_ros_domain_and_pools_the_seeds_as_by_hand(tmp_path, local_ray):
    from sugarl_ros.tools import sweep

    root = Path(__file__).resolve().parents[1]
    storage = tmp_path / "robosuite"
    grid = ["--suite", "robosuite", "--configs", str(root / "configs" / "train.yaml"), "--seeds", "0", "1",
            "--set", *TINY_LAUNCH, "--eval-episodes", "1", "--horizon", "10", "--storage", str(storage),
            "--memory-per-trial", "0.5"]
    trials = sweep.backends.suite("robosuite").sweep_trials(sweep.parse(grid), storage, 1)
    assert [t.key for t in trials] == ["train/seed_0", "train/seed_1"] and all(t.ros for t in trials)
    victim = trials[0]   # its worker is killed once the trainer wrote its first checkpoint
    killed = []

    def kill_its_worker() -> None:
        end = time.monotonic() + 300
        while time.monotonic() < end and not killed:
            if (victim.run_dir / victim.checkpoint).exists() and not (victim.run_dir / "seed_0" / "DONE").exists():
                pid = _process_with("sugarl_ros.tools.experiment", str(victim.run_dir))
                if pid is not None:
                    os.kill(_parent(pid), signal.SIGKILL)
                    killed.append(pid)
            time.sleep(0.05)
    threading.Thread(target=kill_its_worker, daemon=True).start()
    assert sweep.main(grid) == 0
    report = json.loads((storage / "sweep.json").read_text())["trials"]
    assert killed, "the victim's worker was killed mid-run"
    assert {k: o["status"] for k, o in report.items()} == {"train/seed_0": "done", "train/seed_1": "done"}, report
    assert report[victim.key] == {"status": "done", "reason": "resumed", "attempts": 2}
    assert _process_with(str(victim.run_dir)) is None, "a process of the killed trial (its launch, a node) runs on"
    first = (victim.run_dir / "seed_0" / "launch.log").read_text().split("resuming the run")[0]
    assert "SIGTERM: stopping every node" in first and "trainer exited" not in first, "the killed trial's launch ran on"
    domains = set()
    for t in trials:   # each trial: its seed's launch, trained to the end and evaluated, in a ROS domain of its own
        trained = json.loads((t.run_dir / f"seed_{t.key[-1]}" / "checkpoints" / "trainer_state.json").read_text())
        assert trained["updates"] == 6
        launched = (t.run_dir / f"seed_{t.key[-1]}" / "config.yaml").read_text()
        assert f"seed: {t.key[-1]}" in launched and "max_updates: 6" in launched
        log = sweep.log_path(t).read_text()
        claimed = re.findall(r"attempt .* in ROS domain (\d+)", log)
        used = re.findall(r"collect \+ train in ROS domain (\d+)", log)   # what the experiment's launch ran in
        assert used and all(u == c for u, c in zip(used, claimed)), log[-2000:]
        domains.add(claimed[-1])
    assert len(domains) == 2, "the trials shared a ROS domain"
    # the same sweep again runs nothing; another --set is a different trial, named, not reused
    assert sweep.main(grid) == 0
    assert all(o["status"] == "kept" for o in json.loads((storage / "sweep.json").read_text())["trials"].values())
    other = sweep.backends.suite("robosuite").sweep_trials(sweep.parse([*grid, "--set", "shared.gamma=0.9"]), storage, 1)
    kind, why = state(other[0])
    assert kind == "mismatch" and why.endswith("differs from the requested config: launch.shared.gamma missing (asked 0.9)"), why
    # the summary pools the seeds' evaluation episodes: the IQM of the return over both, as by hand
    table = json.loads((storage / "summary.json").read_text())["train"]
    assert table["seeds"] == [0, 1]
    for camera, view in (("learned", "sideview"), ("raster", "look_away")):
        returns = [r for t in trials for r in
                   json.loads((t.run_dir / "eval" / "metrics.json").read_text())["results"][camera][view]["returns"]]
        row = table["rows"][camera][view]
        assert len(returns) == 2 and row["return_iqm"] == pytest.approx(np.mean(returns), abs=1e-9)   # the IQM of 2: their mean
        assert row["seeds"] == {str(s): pytest.approx(r) for s, r in enumerate(returns)}
    assert "| learned | sideview |" in (storage / "summary.md").read_text()
