"""`sugarl-sweep --suite atari|robosuite ...` (alias `sugarl-atari sweep`): a grid of runs on Ray, locally or on a cluster.

Each point of the grid is a trial (`sugarl_ros.core.sweep.Trial`, made by the suite: `backends.suite(name)
.sweep_trials`): one run directory of the suite's own train command (atari: `sugarl-atari train`; robosuite:
`sugarl-experiment` of one launch config and seed, in a ROS domain of its own), with the same files as a run
by hand, run as a Ray task in a process of its own. Before anything runs, every trial's directory
is read (`core.sweep.state`): a finished one whose recorded config equals the requested one is kept, one
whose config differs is reported and left alone, one with a checkpoint is resumed, the rest start. So the
same command after a stop, a crash or on another machine with the same storage goes on where it was, and a
second identical sweep runs nothing.

- Resources: `--num-cpus` for a local Ray (default: this machine's cores), or `--address` to join a running
  cluster; each trial takes `--cpus-per-trial` CPUs (its torch and OpenMP threads set to them),
  `--gpus-per-trial` GPUs and `--memory-per-trial` GB as Ray resources, so Ray never packs more trials on a
  node than it holds.
- Storage: run directories are written straight to `--storage` (default runs/<suite>). On a cluster it must
  be a path every node mounts (NFS, a cluster file system): nothing is synced to the head node.
- Fault tolerance: a trial whose worker dies (a killed process, a lost node) is retried by Ray up to
  `--max-retries` times, each retry resuming from the trial's last checkpoint; then it is reported failed
  with the reason. A trial whose command fails (exit status not 0: a bad checkpoint, an error) is reported
  failed with the last lines of its log, and the others go on.
- Progress: a table of the trials (pending, running with their step, done, failed with the reason), printed
  as it changes; each trial's output goes to `<run dir>.log` beside its run directory.
- Ctrl-C, or SIGTERM to the sweep (a scheduler's stop): the running trials get Ctrl-C, save their checkpoints
  and stop; the same command resumes them.
- The end: `<storage>/sweep.json` (every trial's state and outcome) and the suite's summary (Atari: the
  DQN-full- and human-normalised IQM tables with rliable CIs over runs; robosuite: per config, camera policy
  and start view the IQM of the return over the seeds' episodes) of whatever has finished, and the trials
  still missing.
- `--dry-run` lists the trials, their state and an estimated cost (the median seconds per step of the
  finished trials of the same kind in the storage, times the trial's steps), and runs nothing.
- `--config configs/sweeps/<grid>.yaml` reads these options from a file (its keys are the options' names,
  e.g. `games`, `fovea`, `num_cpus`); options given on the command line win.

    sugarl-sweep --suite atari --games boxing breakout pong --methods sugarl random raster single dqn_full \\
        --fovea 30 --seeds 0 1 2 --profile paper --steps 30000
    sugarl-sweep --config configs/sweeps/atari_paper.yaml --address auto      # the paper's Atari grid on a cluster
    sugarl-sweep --suite robosuite --configs configs/look.yaml --seeds 0 1 2    # launch configs x seeds
"""
from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import yaml

from sugarl_ros.core import backends
from sugarl_ros.core.supervisor import tied_to_this_process
from sugarl_ros.core.sweep import Trial, estimates, state, trial_env

ATTEMPT = "# sugarl-sweep attempt"   # the first line a trial's log gets at each attempt


def suites() -> list[str]:
    """The backends that have a suite of runs, so a sweep (`backends.suite`)."""
    return [name for name in backends.BACKENDS if backends.backend(name).suite]


def build_parser(suite: str | None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sugarl-sweep", description=__doc__.split("\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--suite", choices=suites(), required=suite is None, default=suite,
                        help="the benchmark whose train command each trial runs")
    parser.add_argument("--config", type=Path, help="a sweep file (configs/sweeps/): these options by name")
    parser.add_argument("--storage", "--out", dest="storage", type=Path,
                        help="where the run directories go (default runs/<suite>); on a cluster a path every node mounts")
    parser.add_argument("--address", help="an existing Ray cluster to join ('auto': the one this node belongs to); "
                                          "default: a local Ray with --num-cpus")
    parser.add_argument("--num-cpus", type=int, default=os.cpu_count(), help="CPUs of the local Ray (default: all)")
    parser.add_argument("--cpus-per-trial", type=int, default=1, help="CPUs (and torch threads) each trial gets")
    parser.add_argument("--gpus-per-trial", type=float, default=0.0, help="GPUs each trial gets (a cluster with GPUs)")
    parser.add_argument("--memory-per-trial", type=float, default=4.0, help="GB of memory each trial reserves")
    parser.add_argument("--max-retries", type=int, default=2, help="retries of a trial whose worker died")
    parser.add_argument("--dry-run", action="store_true", help="list the trials and their estimated cost; run nothing")
    if suite is not None:
        backends.suite(suite).add_sweep_arguments(parser)
    return parser


def parse(argv: list[str] | None) -> argparse.Namespace:
    """The options: a sweep file's, then the command line's over them. ValueError names a bad file or key."""
    first = argparse.ArgumentParser(add_help=False)
    first.add_argument("--suite")
    first.add_argument("--config", type=Path)
    known, _ = first.parse_known_args(argv)
    values = {}
    if known.config is not None:
        try:
            values = yaml.safe_load(known.config.read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise ValueError(f"--config {known.config}: {exc}") from None
        if not isinstance(values, dict):
            raise ValueError(f"--config {known.config}: a mapping of option names to values, got {type(values).__name__}")
    suite = known.suite or values.get("suite")
    if suite is not None and suite not in suites():
        raise ValueError(f"suite {suite!r}: one of {', '.join(suites())}")
    parser = build_parser(suite)
    actions = {a.dest: a for a in parser._actions if a.option_strings}
    unknown = sorted(set(values) - set(actions) - {"suite"})
    if unknown:
        raise ValueError(f"--config {known.config}: unknown keys {unknown} (known: {sorted(set(actions) - {'help', 'config'})})")
    tokens = []   # the file's options as if typed first: argparse checks them, and the command line's come after
    for key, value in values.items():
        option = next(o for o in actions[key].option_strings if o.startswith("--"))
        if isinstance(value, dict):   # a mapping (e.g. `set: {shared.gamma: 0.9}`) is its KEY=VALUE items
            value = [f"{k}={v}" for k, v in value.items()]
        if isinstance(actions[key], argparse._StoreTrueAction):
            tokens += [option] if value else []
        elif value != []:   # an empty list is the option not given
            tokens += [option, *map(str, value if isinstance(value, list) else [value])]
    try:
        args = parser.parse_args(tokens + list(sys.argv[1:] if argv is None else argv))
    except SystemExit as exc:
        if exc.code and known.config is not None:
            raise ValueError(f"--config {known.config} or the command line: see argparse's message above") from None
        raise
    # absolute: a trial's worker may start anywhere (on a cluster, where its `ray start` ran)
    args.storage = Path(args.storage or Path("runs") / args.suite).resolve()
    if args.cpus_per_trial < 1 or args.max_retries < 0 or args.memory_per_trial < 0 or args.gpus_per_trial < 0:
        raise ValueError("--cpus-per-trial must be >= 1, --max-retries, --memory-per-trial and --gpus-per-trial >= 0")
    return args


# --- one trial, in a Ray worker ----------------------------------------------------------------------
def log_path(trial: Trial) -> Path:
    """The trial's log, beside its run directory (a fresh run may set the directory aside; the log stays)."""
    return trial.run_dir.with_name(trial.run_dir.name + ".log")


def attempts(trial: Trial, sweep_id: str) -> int:
    """How many times this sweep started the trial (its log's attempt lines)."""
    try:
        return sum(line.startswith(ATTEMPT) and sweep_id in line for line in log_path(trial).read_text().splitlines())
    except OSError:
        return 0


def _ends_mid_line(path: Path) -> bool:
    try:
        with path.open("rb") as f:
            return f.seek(0, 2) > 0 and f.seek(-1, 2) >= 0 and f.read(1) != b"\n"
    except OSError:
        return False


def run_trial(trial: Trial, cpus: int, sweep_id: str) -> dict:
    """Run the trial's command until it exits (resuming where a checkpoint is); Ctrl-C (a cancelled task)
    passes to it, which saves its checkpoint. Returns its exit status and whether it resumed."""
    resume = (trial.run_dir / trial.checkpoint).exists()
    argv = list(trial.command) + ([trial.resume_flag] if resume and trial.resume_flag else [])
    log = log_path(trial)
    log.parent.mkdir(parents=True, exist_ok=True)
    claim = None
    domain = None
    if trial.ros:   # a ROS graph of its own: a free domain of this host
        from domain_coordinator import domain_id
        claim = domain_id()
        domain = claim.__enter__()
    try:
        with log.open("a") as out:
            if _ends_mid_line(log):   # a killed attempt's last line (a progress bar's) has no newline
                out.write("\n")
            out.write(f"{ATTEMPT} {sweep_id} on {os.uname().nodename} pid {os.getpid()}"
                      + ("" if domain is None else f" in ROS domain {domain}")
                      + f" ({'resuming' if resume else 'starting'}): {' '.join(argv)}\n")
            out.flush()
            # it dies with the worker that started it, so a killed worker leaves no orphan training on and a
            # retry is the trial's only process; and Ctrl-C reaches it (a Ray worker blocks SIGINT)
            proc = subprocess.Popen(tied_to_this_process(argv), stdout=out, stderr=subprocess.STDOUT,
                                    env=trial_env(dict(os.environ), cpus, domain))
            try:
                while True:   # in short waits: a cancelled task's KeyboardInterrupt comes between them
                    try:
                        code = proc.wait(timeout=0.5)
                        break
                    except subprocess.TimeoutExpired:
                        continue
            except KeyboardInterrupt:   # the sweep stops: the trial saves its checkpoint and ends
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(timeout=120)
                except subprocess.TimeoutExpired:
                    proc.kill()
                raise
    finally:
        if claim is not None:
            claim.__exit__(None, None, None)
    return {"code": code, "resumed": resume}


def failure(path: Path, limit: int = 400) -> str:
    """Why a trial's command failed, from its log: the last error line ('prog: message', or a traceback's
    'SomeError: message'), else its last lines."""
    try:
        lines = [line for line in path.read_text(errors="replace").splitlines() if line.strip()]
    except OSError:
        return "(no log)"
    said = [line for line in lines if re.match(r"[\w.-]+: ", line) and not line.startswith("#")]
    text = said[-1] if said else " | ".join(lines[-3:])
    return text if len(text) <= limit else text[:limit] + "..."


# --- the sweep ----------------------------------------------------------------------------------------
class Board:
    """Each trial's status (kept, mismatch, pending, running, done, failed, stopped) and the table of them: every
    trial while the grid is small (FULL_TABLE), else the counts and the trials running, failed or mismatched."""

    FULL_TABLE = 40

    def __init__(self, trials: list[Trial], echo=print) -> None:
        self.trials = {t.key: t for t in trials}
        self.status: dict[str, str] = {}
        self.reason: dict[str, str] = {}
        self.echo = echo
        self.started = time.monotonic()
        self._shown = None

    def set(self, key: str, status: str, reason: str = "") -> None:
        self.status[key], self.reason[key] = status, reason

    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for s in self.status.values():
            out[s] = out.get(s, 0) + 1
        return out

    def show(self, force: bool = False) -> None:
        now = {k: (s, self.reason.get(k, "")) for k, s in self.status.items()}
        if now == self._shown and not force:
            return
        self._shown = now
        counts = ", ".join(f"{n} {s}" for s, n in sorted(self.counts().items()))
        self.echo(f"[sweep] {len(self.trials)} trials: {counts} ({time.monotonic() - self.started:.0f} s)")
        small = len(self.trials) <= self.FULL_TABLE
        self.echo(self.table(None if small else ("running", "failed", "mismatch", "stopped")))

    def table(self, only: tuple[str, ...] | None = None) -> str:
        """One line a trial (those of the `only` statuses): key, status, reason."""
        rows = [k for k in self.trials if only is None or self.status.get(k) in only]
        width = max((len(k) for k in rows), default=0)
        return "\n".join(f"  {k:{width}s}  {self.status.get(k, '?'):8s} {self.reason.get(k, '')}".rstrip() for k in rows)


class Starts:
    """Which trials this sweep has started, from their logs' attempt lines; a log is read again only when its
    size changed (a grid of thousands of trials on a network file system)."""

    def __init__(self, sweep_id: str) -> None:
        self.sweep_id, self.sizes, self.counts = sweep_id, {}, {}

    def __call__(self, trial: Trial) -> int:
        try:
            size = log_path(trial).stat().st_size
        except OSError:
            return 0
        if self.sizes.get(trial.key) != size:
            self.sizes[trial.key], self.counts[trial.key] = size, attempts(trial, self.sweep_id)
        return self.counts[trial.key]


def last_step(trial: Trial) -> int | None:
    """The newest training step a trial logged (its progress CSV, e.g. episodes.csv; None: none yet)."""
    try:
        with (trial.run_dir / trial.progress).open("rb") as f:
            f.seek(max(0, f.seek(0, 2) - 200))
            last = f.read().decode(errors="replace").strip().splitlines()[-1]
        return int(last.split(",")[0])
    except (OSError, ValueError, IndexError):
        return None


def done_share(trial: Trial) -> float:
    """The share of a trial's steps its log has (0 without one)."""
    step = last_step(trial)
    return 0.0 if step is None or trial.steps <= 0 else min(1.0, step / trial.steps)


def step_of(trial: Trial) -> str:
    """Where a running trial is ('' : no step logged yet)."""
    step = last_step(trial)
    return "" if step is None else f"step {step:,}/{trial.steps:,}"


def run(trials: list[Trial], args, echo=print) -> dict[str, dict]:
    """Run what the grid still needs on Ray; returns each trial's outcome {status, reason, attempts}."""
    board = Board(trials, echo)
    todo = []
    for t in trials:
        s, why = state(t)
        if s == "done":
            board.set(t.key, "kept", "")
        elif s == "mismatch":
            board.set(t.key, "mismatch", why)
        else:
            board.set(t.key, "pending", "resumes" if s == "resume" else "")
            todo.append(t)
    sweep_id = f"{os.getpid()}-{time.time():.0f}"
    finished = _run_on_ray(todo, args, board, sweep_id) if todo else True
    board.show(force=True)
    if len(board.trials) > Board.FULL_TABLE:
        board.echo(board.table())
    outcomes = {k: {"status": board.status[k], "reason": board.reason[k], "attempts": attempts(board.trials[k], sweep_id)}
                for k in board.trials}
    if not finished:
        raise Stopped(outcomes)
    return outcomes


class Stopped(KeyboardInterrupt):
    """Ctrl-C stopped the sweep; `outcomes` is what each trial got to."""

    def __init__(self, outcomes: dict[str, dict]) -> None:
        super().__init__()
        self.outcomes = outcomes


def check_unique(trials: list[Trial]) -> None:
    """ValueError naming a trial the grid gives twice (a repeated seed, two configs of one name): two tasks
    would write one run directory."""
    seen: dict[str, Trial] = {}
    for t in trials:
        if t.key in seen:
            same = seen[t.key].command == t.command
            raise ValueError(f"the grid gives trial {t.key} twice" + ("" if same else
                             f" with different commands ({' '.join(seen[t.key].command[:4])} ... and "
                             f"{' '.join(t.command[:4])} ...): give the configs different names"))
        seen[t.key] = t


def check_resources(args, ray) -> None:
    """ValueError unless some node of the cluster can hold one trial (Ray would leave it pending for ever)."""
    want = {"CPU": args.cpus_per_trial, "GPU": args.gpus_per_trial, "memory": args.memory_per_trial * 1e9}
    nodes = [n.get("Resources", {}) for n in ray.nodes() if n.get("Alive")]
    if not any(all(n.get(k, 0) >= v for k, v in want.items() if v) for n in nodes):
        most = {k: max((n.get(k, 0) for n in nodes), default=0) for k in want}
        raise ValueError("no node of the Ray cluster can hold a trial: it asks for "
                         f"{args.cpus_per_trial} CPUs, {args.gpus_per_trial:g} GPUs, {args.memory_per_trial:g} GB; the "
                         f"largest node has {most['CPU']:g} CPUs, {most['GPU']:g} GPUs, {most['memory'] / 1e9:.1f} GB")


def why_failed(exc, trial: Trial, args, starts) -> str:
    """A Ray error of a trial's task as its reason."""
    from ray.exceptions import WorkerCrashedError

    first = (str(exc).strip().splitlines() or [""])[0][:300]
    if isinstance(exc, WorkerCrashedError):
        return f"its worker died {starts(trial)} time(s), more than --max-retries {args.max_retries} allows"
    return f"{type(exc).__name__}: {first}"


def _run_on_ray(todo: list[Trial], args, board: Board, sweep_id: str) -> bool:
    """Run the trials; False where Ctrl-C stopped them (each saved its checkpoint)."""
    import ray
    from ray.exceptions import RayError, TaskCancelledError

    # Ctrl-C (SIGINT) stops the sweep even where a shell started it with SIGINT ignored (a background job), and
    # before ray.init: a local Ray's processes, the workers among them, would inherit the ignored SIGINT, and a
    # worker that ignores it cannot be interrupted by a cancel (its trial would be killed unsaved). SIGTERM (a
    # cluster scheduler's stop at a job's time limit, `kill`) does the same, set after ray.init, whose crash
    # handler would otherwise take it. main puts the previous handlers back.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    if not ray.is_initialized():
        ray.init(address=args.address, num_cpus=None if args.address else args.num_cpus, include_dashboard=False,
                 log_to_driver=False, configure_logging=False)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    check_resources(args, ray)
    task = ray.remote(run_trial).options(num_cpus=args.cpus_per_trial, num_gpus=args.gpus_per_trial,
                                         memory=int(args.memory_per_trial * 1e9) or None,
                                         max_retries=args.max_retries, retry_exceptions=False)
    refs = {task.remote(t, args.cpus_per_trial, sweep_id): t for t in todo}
    pending = list(refs)
    starts = Starts(sweep_id)
    last_steps = last_starts = 0.0
    try:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1, timeout=2.0)
            for ref in ready:
                t = refs[ref]
                try:
                    result = ray.get(ref)
                except TaskCancelledError:
                    board.set(t.key, "stopped", "Ctrl-C: its checkpoint is kept")
                    continue
                except RayError as exc:
                    board.set(t.key, "failed", why_failed(exc, t, args, starts))
                    continue
                s, _ = state(t)
                if result["code"] == 0 and s == "done":
                    board.set(t.key, "done", "resumed" if result["resumed"] else "")
                elif result["code"] in (-signal.SIGINT, 128 + signal.SIGINT):   # Ctrl-C reached it first
                    board.set(t.key, "stopped", "Ctrl-C: its checkpoint is kept")
                else:
                    board.set(t.key, "failed", f"exit status {result['code']}: {failure(log_path(t))}")
            if time.monotonic() - last_starts > 5:
                last_starts = time.monotonic()
                for ref in pending:
                    t = refs[ref]
                    if board.status[t.key] == "pending" and starts(t):
                        board.set(t.key, "running", "")
            if time.monotonic() - last_steps > 60:   # a minute on: where the running trials are
                last_steps = time.monotonic()
                for ref in pending:
                    t = refs[ref]
                    if board.status[t.key] == "running":
                        board.set(t.key, "running", step_of(t))
            board.show()
    except KeyboardInterrupt:
        board.echo(f"[sweep] Ctrl-C: stopping {len(pending)} trials (each saves its checkpoint); the same command "
                   "goes on from there")
        for ref in pending:
            ray.cancel(ref)
        ray.wait(pending, num_returns=len(pending), timeout=150)
        for ref in pending:
            board.set(refs[ref].key, "stopped", "Ctrl-C: its checkpoint is kept")
        return False
    return True


def dry_run(trials: list[Trial], args, echo=print) -> None:
    cost = estimates(trials)
    todo = 0.0
    unknown = runs = 0
    width = max(len(t.key) for t in trials)
    for t in trials:
        s, why = state(t)
        est = cost[t.key]
        if s in ("resume", "new"):
            runs += 1
            if est is None:
                unknown += 1
            else:
                todo += est * (1.0 - done_share(t) if s == "resume" else 1.0)
        shown = "?" if est is None else f"{est / 60:.0f} min"
        echo(f"  {t.key:{width}s}  {s:8s} {shown:>8s}  {why if s == 'mismatch' else ''}")
    slots = max(1, (args.num_cpus or 1) // args.cpus_per_trial)
    echo(f"[sweep] {len(trials)} trials; to run: {runs}, about "
         f"{todo / 3600:.1f} CPU-slot hours ({todo / 3600 / slots:.1f} h on {slots} slots)"
         + (f" besides {unknown} of a kind none has finished yet" if unknown else "")
         + "; estimates: the finished trials of each kind here (a resumed one: what its log has left)")


def write_report(trials: list[Trial], outcomes: dict[str, dict], args, echo=print) -> None:
    """sweep.json, the suite's summary of whatever finished, and the trials still missing."""
    storage = Path(args.storage)
    storage.mkdir(parents=True, exist_ok=True)
    states = {t.key: state(t)[0] for t in trials}
    missing = [k for k, s in states.items() if s != "done"]
    mismatched = [k for k, s in states.items() if s == "mismatch"]
    (storage / "sweep.json").write_text(json.dumps({"trials": outcomes, "missing": missing}, indent=1))
    suite = backends.suite(args.suite)
    if suite.evaluated(storage):
        suite.summary(storage, echo=False)
        if missing:   # the summary is of every finished run in the storage: what the grid lacks is said below it
            with (storage / "summary.md").open("a") as f:
                f.write(f"\nMissing from the sweep ({len(missing)} of {len(trials)} trials not finished): "
                        + ", ".join(missing) + "\n")
                if mismatched:
                    f.write(f"\nOf them, run with another config than the sweep asks (their runs are in the tables "
                            f"above, under their own config): {', '.join(mismatched)}\n")
        echo(f"[sweep] summary of the finished trials: {storage / 'summary.md'}")
    if missing:
        echo(f"[sweep] {len(missing)} of {len(trials)} trials not finished: " + ", ".join(missing))


def main(argv: list[str] | None = None) -> int:
    try:
        args = parse(argv)
        trials = backends.suite(args.suite).sweep_trials(args, Path(args.storage), args.cpus_per_trial)
        check_unique(trials)
    except ValueError as exc:
        print(f"sugarl-sweep: {exc}", file=sys.stderr)
        return 2
    if not trials:
        print("sugarl-sweep: the grid is empty", file=sys.stderr)
        return 2
    if args.dry_run:
        dry_run(trials, args)
        return 0
    before = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        outcomes = run(trials, args)
    except Stopped as stop:   # what finished is reported as ever; the same command goes on
        write_report(trials, stop.outcomes, args)
        return 130
    except KeyboardInterrupt:
        return 130
    except ValueError as exc:   # the cluster cannot hold a trial
        print(f"sugarl-sweep: {exc}", file=sys.stderr)
        return 2
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)
    write_report(trials, outcomes, args)
    failed = [k for k, o in outcomes.items() if o["status"] in ("failed", "mismatch")]
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
