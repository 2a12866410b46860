"""The process supervisor behind `sugarl-launch` (pure: subprocesses and signals, no ROS): one process (group)
per node or container, logs forwarded and kept, respawn and required rules, the shutdown order that
keeps every recorded step, and a lock file while it runs.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import yaml

from sugarl_ros.core.durable import write_text_atomically
from sugarl_ros.core.launch_config import BAD_CONFIG, EXECUTABLES, LaunchConfig, NodeSpec, _substitute, container_spec, parameters_of

SIGINT_GRACE = 5.0     # s after SIGINT before SIGTERM
SIGTERM_GRACE = 5.0    # s after SIGTERM before SIGKILL

# Runs in a child before its command, then execs the command: the child gets the signal argv[2] when the
# thread that started it dies (Linux's PR_SET_PDEATHSIG, kept across exec), so a parent killed outright
# (SIGKILL, the OOM killer, a dead Ray worker) leaves no orphan running on; and what the parent blocked or
# ignored (a Ray worker blocks SIGINT) is the default again, so Ctrl-C reaches the command.
LIFELINE = ("import ctypes, os, signal, sys\n"
            "try:\n    ctypes.CDLL(None, use_errno=True).prctl(1, int(sys.argv[2]))\nexcept (OSError, AttributeError):\n    pass\n"
            "if os.getppid() != int(sys.argv[1]):\n    sys.exit('the process that started this one is gone')\n"
            "signal.pthread_sigmask(signal.SIG_SETMASK, [])\nsignal.signal(signal.SIGINT, signal.SIG_DFL)\n"
            "os.execvp(sys.argv[3], sys.argv[3:])\n")


def tied_to_this_process(argv: list[str], sig: int = signal.SIGKILL) -> list[str]:
    """`argv` as a command that gets `sig` when this process (the thread starting it) dies (LIFELINE)."""
    return [sys.executable, "-c", LIFELINE, str(os.getpid()), str(int(sig)), *map(str, argv)]


@dataclass
class Process:
    """One node process of the launch (one node, or the nodes of a container) and its restarts."""

    spec: NodeSpec
    group: str                         # namespace ('' : root)
    command: list[str]
    log_path: Path
    popen: subprocess.Popen | None = None
    retries: int = 0
    restart_at: float | None = None
    finished: bool = False             # ended and will not be restarted
    returncode: int | None = None
    records: bool = False              # runs a recorder (stopped after the others)

    @property
    def label(self) -> str:
        return f"{self.group}/{self.spec.name}" if self.group else self.spec.name


class Launcher:
    def __init__(self, cfg: LaunchConfig, only: str | None = None, out=sys.stdout) -> None:
        self.cfg, self.only, self.out = cfg, only, out
        self.run_dir = Path(cfg.runs_dir) / cfg.name
        self.processes: list[Process] = []
        self.stop_requested = False
        self.exit_code = 0
        self._print_lock = threading.Lock()
        self._threads: list[threading.Thread] = []
        self._warned: set[str] = set()

    def say(self, line: str, label: str = "launch") -> None:
        with self._print_lock:
            print(f"[{label}] {line}", file=self.out, flush=True)

    # --- the processes ------------------------------------------------------------------------
    def plan(self) -> list[Process]:
        """Every process of the config (for --only, of one role), with the params files written."""
        (self.run_dir / "logs").mkdir(parents=True, exist_ok=True)
        (self.run_dir / "params").mkdir(parents=True, exist_ok=True)
        groups = [f"actor_{k}" for k in range(self.cfg.actors)]
        containers: dict[tuple[str, str], list[tuple[NodeSpec, Path]]] = {}
        for spec in self.cfg.nodes:
            if self.only is not None and spec.role != ONLY[self.only]:
                continue
            targets = [(g, self.cfg.seed + k) for k, g in enumerate(groups)] if spec.role == "actor" else [("", self.cfg.seed)]
            for group, seed in targets:
                params_file = self._params_file(spec, group, seed)
                if spec.container:
                    if (spec.container, group) not in containers:   # the process takes the place of its first node
                        containers[spec.container, group] = []
                        self.processes.append(Process(spec, group, [], Path()))
                    containers[spec.container, group].append((spec, params_file))
                    continue
                command = [sys.executable, "-m", spec.module or EXECUTABLES[spec.executable], "--ros-args", "-r", f"__node:={spec.name}"]
                command += self._group_args(group) + ["--params-file", str(params_file)]
                if self._uses_sim_time(spec, group):
                    command += ["-p", "use_sim_time:=true"]
                self.processes.append(Process(spec, group, command, self._log_path(spec.name, group),
                                              records=spec.executable == "recorder"))
        for i, proc in enumerate(self.processes):
            if proc.spec.container:
                members = containers[proc.spec.container, proc.group]
                command = [sys.executable, "-m", "sugarl_ros.ros.container"]
                for spec, params_file in members:
                    command += ["--node", spec.name, spec.module or EXECUTABLES[spec.executable], str(params_file)]
                    command += ["--sim-time", spec.name] if self._uses_sim_time(spec, proc.group) else []
                command += ["--ros-args", *self._group_args(proc.group)]
                name, nodes = proc.spec.container, [m for m, _ in members]
                self.processes[i] = Process(container_spec(name, nodes), proc.group, command, self._log_path(name, proc.group),
                                            records=any(m.executable == "recorder" for m in nodes))
                self._warn_if_settings_differ(self.processes[i].spec, nodes)
        return self.processes

    def _warn_if_settings_differ(self, spec: NodeSpec, members: list[NodeSpec]) -> None:
        """Say once (not per group) when a container's process settings overrule its nodes' own."""
        name = spec.container
        overruled = [m.name for m in members if m.respawn != spec.respawn or m.required != spec.required]
        if overruled and name not in self._warned:
            self._warned.add(name)
            self.say(f"container {name}: the process is {'required' if spec.required else 'not required'} and "
                     f"{'respawns' if spec.respawn else 'does not respawn'}, which overrules the settings of "
                     f"{', '.join(overruled)} (give a node its own process: --set nodes.NODE.container=)")

    def _params_file(self, spec: NodeSpec, group: str, seed: int) -> Path:
        values = {"group": group or "learner", "seed": seed, "run_dir": str(self.run_dir.resolve()), "actors": self.cfg.actors}
        fqn = f"/{group}/{spec.name}" if group else f"/{spec.name}"
        path = self.run_dir / "params" / (f"{group}.{spec.name}.yaml" if group else f"{spec.name}.yaml")
        given = parameters_of(self.cfg, spec.name)   # its own ({shared.NAME} substituted) and the shared ones
        path.write_text(yaml.safe_dump({fqn: {"ros__parameters": _substitute(given, values)}}, sort_keys=False))
        return path

    def _log_path(self, name: str, group: str) -> Path:
        return self.run_dir / "logs" / (f"{group}.{name}.log" if group else f"{name}.log")

    @staticmethod
    def _group_args(group: str) -> list[str]:
        return ["-r", f"__ns:=/{group}", "-r", f"/clock:=/{group}/clock"] if group else []

    @staticmethod
    def _uses_sim_time(spec: NodeSpec, group: str) -> bool:
        return bool(spec.sim_time and group and spec.executable != "sim_bridge")

    def _start(self, proc: Process) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1", RCUTILS_COLORIZED_OUTPUT="0", RCUTILS_LOGGING_BUFFERED_STREAM="1")
        log = open(proc.log_path, "a", buffering=1)
        log.write(f"--- {time.strftime('%Y-%m-%d %H:%M:%S')} start {proc.retries}: {' '.join(proc.command)}\n")
        # a launcher killed outright stops its nodes as a SIGTERM does (they end; nothing runs on unwatched)
        proc.popen = subprocess.Popen(tied_to_this_process(proc.command, signal.SIGTERM), stdout=subprocess.PIPE,
                                      stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True, env=env,
                                      text=True, errors="replace", bufsize=1)
        proc.restart_at = None
        thread = threading.Thread(target=self._forward, args=(proc, proc.popen, log), daemon=True)
        thread.start()
        self._threads.append(thread)
        self.say(f"started {proc.label} (pid {proc.popen.pid})")
        self._write_pids()

    def _forward(self, proc: Process, popen: subprocess.Popen, log) -> None:
        for line in popen.stdout:
            line = line.rstrip("\n")
            log.write(line + "\n")
            self.say(line, proc.label)
        log.close()

    def _write_pids(self) -> None:
        pids = {p.label: (p.popen.pid if p.popen is not None and p.popen.poll() is None else None) for p in self.processes}
        write_text_atomically(self.run_dir / "pids.json", json.dumps(pids, indent=1))

    def _running(self) -> list[Process]:
        return [p for p in self.processes if p.popen is not None and p.popen.poll() is None]

    # --- the loop -----------------------------------------------------------------------------
    def run(self) -> int:
        if not self.plan():
            self.say(f"nothing to start (--only {self.only})")
            return BAD_CONFIG
        try:
            for proc in self.processes:
                self._start(proc)
            while not self.stop_requested:
                now = time.monotonic()
                for proc in self.processes:
                    if proc.popen is not None and proc.returncode is None and proc.popen.poll() is not None:
                        self._exited(proc, now)
                    if proc.restart_at is not None and now >= proc.restart_at and not self.stop_requested:
                        self._start(proc)
                        proc.returncode = None
                if all(p.finished for p in self.processes):
                    self.say("every node has ended")
                    break
                time.sleep(0.05)
        except Exception as exc:   # the launcher's own failure (a log or pid file, a start): stop every node
            self.say(f"launcher error: {type(exc).__name__}: {exc}; stopping every node")
            self.exit_code = self.exit_code or 1
        finally:
            self.shutdown()
        return self.exit_code

    def _exited(self, proc: Process, now: float) -> None:
        code = proc.popen.returncode
        proc.returncode = code
        self._write_pids()
        described = f"signal {-code}" if code < 0 else f"code {code}"
        if self.stop_requested:
            return
        retries_left = proc.spec.respawn_max_retries < 0 or proc.retries < proc.spec.respawn_max_retries
        if proc.spec.required and not (proc.spec.respawn and code != 0 and retries_left):
            self.say(f"{proc.label} exited with {described}; it is required: stopping the launch")
            if code != 0:
                self.exit_code = 128 - code if code < 0 else code
            proc.finished = True
            self.stop_requested = True
            return
        if proc.spec.respawn and retries_left:
            proc.retries += 1
            proc.restart_at = now + proc.spec.respawn_delay
            self.say(f"{proc.label} exited with {described}; respawning in {proc.spec.respawn_delay} s (restart {proc.retries})")
            return
        self.say(f"{proc.label} exited with {described}" + ("; no restarts left" if proc.spec.respawn else ""))
        proc.finished = True
        if code != 0:
            self.exit_code = self.exit_code or 1

    def request_stop(self, signum, _frame) -> None:
        if not self.stop_requested:
            self.say(f"{signal.Signals(signum).name}: stopping every node")
        self.stop_requested = True

    @staticmethod
    def _signal(processes: list[Process], sig: signal.Signals) -> None:
        for proc in processes:
            try:
                os.killpg(proc.popen.pid, sig)
            except ProcessLookupError:
                pass

    @staticmethod
    def _wait(processes: list[Process], until: float) -> None:
        while time.monotonic() < until and any(p.popen.poll() is None for p in processes):
            time.sleep(0.05)

    def shutdown(self) -> None:
        """SIGINT to every process but the recorders' and, once those have ended (or SIGINT_GRACE after), to
        the recorders: a step made while a bag was closing would be lost from it. SIGTERM to whatever still
        runs SIGINT_GRACE after the recorders' SIGINT (every process has 2 × SIGINT_GRACE after the first
        SIGINT: a trainer saving its checkpoint is not cut short because the recorders stopped quickly),
        SIGKILL SIGTERM_GRACE after that; waits for all."""
        first = time.monotonic()
        others = [p for p in self._running() if not p.records]
        self._signal(others, signal.SIGINT)
        self._wait(others, first + SIGINT_GRACE)
        self._signal([p for p in self._running() if p.records], signal.SIGINT)
        self._wait(self._running(), time.monotonic() + SIGINT_GRACE)
        for sig, grace in ((signal.SIGTERM, SIGTERM_GRACE), (signal.SIGKILL, 5.0)):
            running = self._running()
            if not running:
                break
            self.say(f"{', '.join(p.label for p in running)} still running: {sig.name}")
            self.exit_code = self.exit_code or 1
            self._signal(running, sig)
            self._wait(running, time.monotonic() + grace)
        for proc in self.processes:
            if proc.popen is not None:
                code = proc.popen.wait()
                if proc.returncode is None and code > 0:    # it failed while shutting down (a death by the
                    # signal sent to stop it is not a failure: e.g. SIGINT racing a clean exit)
                    self.say(f"{proc.label} exited with {'signal ' + str(-code) if code < 0 else 'code ' + str(code)} "
                             "while stopping")
                    self.exit_code = self.exit_code or 1
                proc.returncode = code
                try:   # anything the node left in its process group goes too
                    os.killpg(proc.popen.pid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass
        for thread in self._threads:
            thread.join(timeout=2)
        self._write_pids()
        self.say(f"stopped (exit code {self.exit_code})")


LAUNCHES = "launches"   # <run dir>/launches/<launcher pid>.json while a launcher runs there
ONLY = {"actors": "actor", "learner": "learner"}


def live_launches(path: Path) -> list[dict]:
    """The launchers running now in `path` or in its subdirectories (a demo's parts, an experiment's
    seeds): their lock files whose launcher process is alive (a killed launcher's are stale)."""
    found = []
    dirs = [path] + (sorted(d for d in path.iterdir() if d.is_dir()) if path.is_dir() else [])
    for lock in (f for d in dirs for f in sorted((d / LAUNCHES).glob("*.json"))):
        try:
            entry = json.loads(lock.read_text())
            pid = int(entry["pid"])
            alive = "sugarl_ros.tools.launch" in Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")
        except (OSError, ValueError, KeyError, TypeError):
            alive = False
        if alive:
            found.append(dict(entry, dir=str(lock.parent.parent)))
    return found


class LaunchLock:
    """`<run dir>/launches/<pid>.json` while this launcher runs: what `live_launches` finds."""

    def __init__(self, run_dir: Path, only: str | None) -> None:
        self.path = run_dir / LAUNCHES / f"{os.getpid()}.json"
        self.path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomically(self.path, json.dumps({"pid": os.getpid(), "only": only or "all", "started": time.time()}))

    def __enter__(self) -> "LaunchLock":
        return self

    def __exit__(self, *exc) -> None:
        self.path.unlink(missing_ok=True)
