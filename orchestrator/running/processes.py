"""Child processes of a run: spawned in their own process group, tied to the
orchestrator's life (PR_SET_PDEATHSIG), stopped by PID, never orphaned."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

from subcdm.core.processes import die_with_parent, stop_all

# Memory a run needs on this host (measured: benchmarks/bench_emulator.py,
# docs/speed.md): each robot process ~5.5 MB PSS (forked from the
# zygote, so most pages are shared); world, gate, zygote and orchestrator
# (with the recorder) together stay under ~300 MB.
ROBOT_PROCESS_MB = 5.5
RUN_BASE_MB = 300.0


def available_memory_mb():
    """MemAvailable of /proc/meminfo, lowered by a cgroup v2 memory limit; None if unknown."""
    avail = None
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) / 1024
    except OSError:
        return None
    try:
        with open("/sys/fs/cgroup/memory.max") as fh:
            limit = fh.read().strip()
        with open("/sys/fs/cgroup/memory.current") as fh:
            used = int(fh.read())
        if limit != "max" and avail is not None:
            avail = min(avail, (int(limit) - used) / 2**20)
    except (OSError, ValueError):
        pass
    return avail


def check_room_for_robots(robots: int, embedded_router: bool = True):
    """Before anything is forked: can this host hold ``robots`` robot processes?
    A ConfigError naming the key, instead of a swapping or half-started run."""
    from subcdm.core.config import ConfigError
    need = RUN_BASE_MB + robots * ROBOT_PROCESS_MB
    avail = available_memory_mb()
    if avail is not None and need > avail:
        fit = max(0, int((avail - RUN_BASE_MB) / ROBOT_PROCESS_MB))
        raise ConfigError(
            f"'robots' = {robots}: {robots} robot processes need about {need / 1024:.1f} GB "
            f"({ROBOT_PROCESS_MB} MB each + {RUN_BASE_MB:.0f} MB for world, gate and "
            f"orchestrator), more than the {avail / 1024:.1f} GB available here (MemAvailable); "
            f"at most ~{fit} robots fit, or use `subcdm simulate` (one process)")
    if embedded_router:
        # the embedded router holds one socket per robot in its process (the
        # gate's or this one: a child inherits the raised limit) and admits at
        # most router_max_sessions() sessions (core/zenoh_session.py)
        from subcdm.core.zenoh_session import raise_open_files, router_max_sessions
        sessions = robots + 4          # the robots, world, gate, orchestrator, recorder
        try:
            cap = router_max_sessions()
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        if sessions > cap:
            raise ConfigError(
                f"'robots' = {robots}: the embedded router admits at most {cap} sessions "
                f"(SUBCDM_ROUTER_MAX_SESSIONS), fewer than the {sessions} this run opens; "
                f"set SUBCDM_ROUTER_MAX_SESSIONS={sessions} or more")
        try:
            raise_open_files(robots + 256)
        except ValueError as exc:
            raise ConfigError(f"'robots' = {robots}: the embedded router {exc}") from None


class ForkedProcess:
    """A robot process forked by the zygote (agent/zygote.py), with the parts
    of Popen's interface the group uses; the zygote reports its exit."""

    def __init__(self, pid: int):
        self.pid = pid
        self.returncode = None
        self._done = threading.Event()

    def poll(self):
        return self.returncode

    def wait(self, timeout=None):
        if not self._done.wait(timeout):
            raise subprocess.TimeoutExpired(f"robot pid {self.pid}", timeout)
        return self.returncode

    def kill(self):
        if self.returncode is None:
            try:
                os.kill(self.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass

    def _exited(self, code: int):
        self.returncode = code
        self._done.set()


class Zygote:
    """The pre-loaded robot-process factory and the thread reading its reports."""

    def __init__(self, env=None, tag=()):
        # ``tag`` (e.g. --run RUN) only labels the command line, which forked
        # robots inherit, so they can be found in the process table
        self.proc = subprocess.Popen([sys.executable, "-m", "subcdm.agent.zygote", *tag],
                                     stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, start_new_session=True,
                                     preexec_fn=die_with_parent, env=env, close_fds=True)
        self.by_pid = {}
        self.waiting = {}      # name -> (Event, [ForkedProcess])
        self.lock = threading.Lock()
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self):
        for line in self.proc.stdout:
            parts = line.decode().split()
            if len(parts) != 3:
                continue
            if parts[0] == "pid":
                fp = ForkedProcess(int(parts[2]))
                with self.lock:
                    self.by_pid[fp.pid] = fp
                    ev, box = self.waiting.pop(parts[1])
                box.append(fp)
                ev.set()
            elif parts[0] == "exit":
                with self.lock:
                    fp = self.by_pid.get(int(parts[1]))
                if fp is not None:
                    fp._exited(int(parts[2]))
        with self.lock:                       # the zygote is gone: so are its children
            for fp in self.by_pid.values():
                if fp.returncode is None:
                    fp._exited(-signal.SIGKILL)

    def spawn(self, name: str, log: str, argv: list, env=None,
              timeout: float = 10.0) -> ForkedProcess:
        """``env``: variables added to the child's environment (over the pipe)."""
        ev, box = threading.Event(), []
        with self.lock:
            self.waiting[name] = (ev, box)
        req = {"spawn": name, "log": log, "argv": list(argv), "env": dict(env or {})}
        self.proc.stdin.write((json.dumps(req) + "\n").encode())
        self.proc.stdin.flush()
        if not ev.wait(timeout):
            raise RuntimeError(f"the robot-process zygote did not start {name}")
        return box[0]

    def close(self):
        try:
            self.proc.stdin.close()
        except Exception:
            pass
        try:
            self.proc.wait(2.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


class ProcessGroup:
    def __init__(self, log_dir=None):
        self.procs = {}        # name -> Popen or ForkedProcess
        self.log_dir = log_dir
        self._logs = []
        self.zygote = None

    def spawn_robot(self, name: str, args: list, env=None, tag=(), child_env=None):
        """A robot process forked from the pre-loaded zygote (fast start-up);
        ``env``: the zygote's environment, ``child_env``: this robot's own
        variables on top of it (its password)."""
        if self.zygote is None:
            self.zygote = Zygote(env, tag)
        log = "-"
        if self.log_dir:
            os.makedirs(self.log_dir, exist_ok=True)
            log = os.path.join(self.log_dir, f"{name.replace('/', '_')}.log")
        proc = self.zygote.spawn(name.replace("/", "_"), log, args, child_env)
        self.procs[name] = proc
        return proc

    def spawn(self, name: str, module: str, args: list, env=None):
        out = subprocess.DEVNULL
        if self.log_dir:
            os.makedirs(self.log_dir, exist_ok=True)
            out = open(os.path.join(self.log_dir, f"{name.replace('/', '_')}.log"), "wb")
            self._logs.append(out)
        proc = subprocess.Popen([sys.executable, "-m", module, *args], stdin=subprocess.DEVNULL,
                                stdout=out, stderr=subprocess.STDOUT if self.log_dir else out,
                                start_new_session=True, preexec_fn=die_with_parent,
                                env=env, close_fds=True)
        self.procs[name] = proc
        return proc

    def pid(self, name: str) -> int:
        return self.procs[name].pid

    def exited(self):
        """(name, returncode) of children that have exited."""
        return [(n, p.returncode) for n, p in self.procs.items() if p.poll() is not None]

    def signal(self, name: str, sig):
        """Send ``sig`` to child ``name``; ProcessLookupError (naming it and how
        it ended) if there is no such live process: a fault that cannot be
        injected is reported, not skipped in silence."""
        p = self.procs.get(name)
        if p is None:
            raise ProcessLookupError(f"no process {name!r} was started")
        code = p.poll()
        if code is None:
            try:
                os.kill(p.pid, sig)
                return
            except ProcessLookupError:
                code = p.poll()
        raise ProcessLookupError(f"process {name!r} (pid {p.pid}) is gone"
                                 + (f" (exit code {code})" if code is not None else ""))

    def stop_all(self, grace_s: float = 1.0):
        """SIGCONT (frozen children cannot act on SIGTERM) and SIGTERM every
        child, wait up to ``grace_s``, then SIGKILL what is left; reap all.
        (The run's stop budget is 3 s from Ctrl-C to the last process gone:
        up to 1 s waiting for the final reports, this grace, then the kill.)"""
        stop_all(self.procs.values(), grace_s)
        for fh in self._logs:
            fh.close()
        self._logs = []
        if self.zygote is not None:
            self.zygote.close()
            self.zygote = None
