"""``subcdm run`` as a user runs it, in a subprocess: Ctrl-C (SIGINT to its
process group) and SIGTERM stop every process of the run within 3 s with no
orphan and a complete results file (at 20 robots, and at 100 after a kill -9
of one robot, which the run survives); a crashed world or range gate is a
'failed' run with a clear error and a non-zero exit, never a hang; and even a
SIGKILLed orchestrator leaves no robot process behind."""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from conftest import measured, state_of
from subcdm.orchestrator.observing.results import REQUIRED_KEYS
from proctable import descendants_of, processes_with, role_of, run_id_of, wait_gone, wait_until

SUBCDM = os.path.join(os.path.dirname(sys.executable), "subcdm")
ROBOTS = 20
MAX_TIME = 600.0       # far longer than any test waits: the run is always cut short


class CliRun:
    """``subcdm run`` in its own session, as a shell would start it."""

    def __init__(self, out_dir, name="life", robots=ROBOTS):
        self.out_dir, self.name, self.robots = out_dir, name, robots
        self.proc = subprocess.Popen(
            [SUBCDM, "run", "--strategy", "distributed", "--robots", str(robots),
             "--black", "0.44", "--seed", "5", "--max-time", str(MAX_TIME),
             "--out", str(out_dir), "--name", name],
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            start_new_session=True, cwd=str(out_dir))
        self.stdout, self.stderr = [], []
        self.readers = [threading.Thread(target=self._drain, args=(fh, buf), daemon=True)
                        for fh, buf in ((self.proc.stdout, self.stdout),
                                        (self.proc.stderr, self.stderr))]
        for t in self.readers:
            t.start()
        self.run_id = None
        self.pids = {}

    @staticmethod
    def _drain(fh, buf):
        for chunk in iter(lambda: fh.read1(4096), b""):
            buf.append(chunk)

    def _drained(self):
        # once the run has exited, what it wrote last may still be in the pipe:
        # its reader ends at EOF (seen once under load: the last line missing)
        if self.proc.poll() is not None:
            for t in self.readers:
                t.join(10)

    def err(self) -> str:
        self._drained()
        return b"".join(self.stderr).decode(errors="replace")

    def out(self) -> str:
        self._drained()
        return b"".join(self.stdout).decode(errors="replace")

    def wait_running(self, timeout=60.0):
        """Until world, gate and every robot process run and at least 100
        ticks (the first progress line) are done."""
        def all_up():      # (a child between fork and exec still shows our argv)
            kids = descendants_of(self.proc.pid)   # world, gate, zygote, its robots
            return (len(kids) == self.robots + 3 and all(run_id_of(a) for a in kids.values())
                    and kids)
        kids = wait_until(all_up, timeout, step=0.05)
        assert kids, f"the run's processes did not all start: {self.err()[-2000:]}"
        self.pids = kids
        ids = {run_id_of(argv) for argv in kids.values()}
        assert len(ids) == 1 and None not in ids
        self.run_id = ids.pop()
        assert wait_until(lambda: " t=" in self.err() or self.proc.poll() is not None,
                          timeout), "no progress line"
        assert self.proc.poll() is None, f"subcdm run ended early: {self.err()[-2000:]}"
        assert set(processes_with(self.run_id)) == set(self.pids)

    def pid_of(self, role):
        [pid] = [p for p, argv in self.pids.items() if role_of(argv) == role]
        return pid

    def result(self):
        with open(os.path.join(self.out_dir, f"{self.name}.json")) as fh:
            return json.load(fh)

    def kill(self):
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(5)
        for t in self.readers:
            t.join(5)


@pytest.fixture
def cli(tmp_path):
    runs = []

    def start(name="life", robots=ROBOTS):
        run = CliRun(tmp_path, name, robots)
        runs.append(run)
        return run
    yield start
    for run in runs:                 # whatever happened, leave nothing running
        run.kill()
        if run.run_id:
            for pid in processes_with(run.run_id):
                os.kill(pid, signal.SIGKILL)


def _ppid(pid):
    with open(f"/proc/{pid}/stat") as fh:
        return int(fh.read().rsplit(")", 1)[1].split()[1])


def stopped_within(run, limit, reaped=True):
    """Seconds until the orchestrator and every process of the run are gone.
    ``reaped=False``: the orchestrator died first, so its children were
    re-parented to init, which may not have reaped them yet (zombies, dead)."""
    t0 = time.monotonic()
    left = wait_gone(run.run_id, limit + 2.0)
    try:
        run.proc.wait(max(0.1, limit + 2.0 - (time.monotonic() - t0)))
    except subprocess.TimeoutExpired:
        pass

    def ended(pid):
        state = state_of(pid)
        return state is None or (state == "Z" and not reaped)
    # a process in its exit path has no command line any more (its memory is
    # being freed), so wait_gone no longer sees it, yet it is still R for a
    # moment: wait for each one to end, within the same limit
    wait_until(lambda: all(map(ended, run.pids)), max(0.1, limit + 2.0 - (time.monotonic() - t0)))
    elapsed = time.monotonic() - t0
    assert run.proc.poll() is not None, "subcdm run did not exit"
    assert not left, f"processes of the run left: {left}"
    left_pids = {pid: state_of(pid) for pid in run.pids if not ended(pid)}
    assert not left_pids, f"processes left (pid: state): {left_pids}"
    return elapsed


def assert_complete_up_to_now(result, run, lost=()):
    missing = [k for k in REQUIRED_KEYS if k not in result]
    assert not missing, f"results file lacks {missing}"
    assert result["run_id"] == run.run_id and result["engine"] == "emulator"
    ticks = result["ticks"]
    assert 100 <= ticks < MAX_TIME * 10
    assert result["sim_time_s"] == ticks / 10
    assert len(result["dm_robots_per_s"]) == math.ceil(ticks / 10)
    assert len(result["trace_sha256"]) == 64
    assert result["robots"] == run.robots and result["strategy"] == "distributed"
    assert [x["id"] for x in result["lost_robots"]] == list(lost), \
        "robots stopping at the end are not lost"
    d = result["dropped_messages"]
    assert (d["world"], d["gate"], d["orchestrator"], d["agents"]) == ({}, {}, 0, 0), d
    if not lost:
        # the tick cut short by the stop is nobody's: no robot late, nothing stale
        assert result["late_robot_ticks"] == {"world": 0, "gate": 0}


@pytest.mark.timeout(90)
@pytest.mark.parametrize("sig", [pytest.param("SIGINT", marks=pytest.mark.slow), "SIGTERM"])
def test_interrupt_stops_everything_and_writes_the_result(cli, sig):
    run = cli()
    run.wait_running()
    t_sig = time.monotonic()
    if sig == "SIGINT":
        os.killpg(run.proc.pid, signal.SIGINT)      # what Ctrl-C in a terminal does
    else:
        os.kill(run.proc.pid, signal.SIGTERM)
    elapsed = stopped_within(run, 3.0)
    measured(f"{sig}: every process of the run gone after, s", round(elapsed, 2))
    assert elapsed <= 3.0
    assert run.proc.returncode == 130
    result = run.result()
    assert result["status"] == "interrupted"
    assert_complete_up_to_now(result, run)
    assert "[interrupted]" in run.out()
    assert time.monotonic() - t_sig < 10


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_at_100_robots_a_killed_robot_is_lost_and_ctrl_c_stops_everything(cli):
    """The two lifecycle faults at the emulator's full size: kill -9 of one of
    100 robot processes (the run goes on without it), then Ctrl-C of the run:
    every process gone within the 3 s budget, the result complete so far."""
    run = cli("life100", robots=100)
    run.wait_running(timeout=120)
    # the robots: the zygote's children (they carry its command line)
    [zygote] = [p for p, argv in run.pids.items() if role_of(argv) == "subcdm.agent.zygote"
                and _ppid(p) == run.proc.pid]
    robots = sorted(p for p in run.pids if _ppid(p) == zygote)
    assert len(robots) == 100
    victim_pid = robots[37]
    os.kill(victim_pid, signal.SIGKILL)
    # the run goes on: world and gate stop waiting for it after the lease
    # (1 s); a new progress line (every 100 ticks) shows ticks still coming
    lines = run.err().count(" t=")
    assert wait_until(lambda: run.err().count(" t=") > lines or run.proc.poll() is not None, 60)
    assert run.proc.poll() is None, f"the run ended after the kill: {run.err()[-2000:]}"
    os.killpg(run.proc.pid, signal.SIGINT)
    elapsed = stopped_within(run, 3.0)
    measured("100 robots, Ctrl-C: every process of the run gone after, s", round(elapsed, 2))
    assert elapsed <= 3.0
    assert run.proc.returncode == 130
    result = run.result()
    assert result["status"] == "interrupted"
    [lost] = result["lost_robots"]
    assert_complete_up_to_now(result, run, lost=[lost["id"]])
    assert lost["exit_code"] == -signal.SIGKILL
    assert result["robots_down_per_s"][-1] == 1


@pytest.mark.timeout(90)
@pytest.mark.slow
@pytest.mark.parametrize("victim", ["world", "gate"])
def test_a_crashed_world_or_gate_fails_the_run_without_hanging(cli, victim):
    run = cli()
    run.wait_running()
    os.kill(run.pid_of(victim), signal.SIGKILL)
    elapsed = stopped_within(run, 10.0)
    measured(f"kill -9 of the {victim}: subcdm run exited after, s", round(elapsed, 2))
    assert run.proc.returncode not in (0, 130) and run.proc.returncode > 0
    process = {"world": "world", "gate": "gate"}[victim]
    err = run.err()
    assert f"the {process} process exited with code -9" in err, err[-2000:]
    result = run.result()
    assert result["status"] == "failed"
    assert f"the {process} process exited with code -9" in result["error"]
    missing = [k for k in REQUIRED_KEYS if k not in result]
    assert not missing
    assert result["ticks"] >= 100


@pytest.mark.timeout(60)
def test_a_killed_orchestrator_takes_its_processes_with_it(cli):
    run = cli()
    run.wait_running()
    os.kill(run.proc.pid, signal.SIGKILL)
    elapsed = stopped_within(run, 3.0, reaped=False)
    measured("kill -9 of subcdm run: every process of the run gone after, s", round(elapsed, 2))
    assert elapsed <= 3.0
    # the run's password dictionary and router config were removed once the
    # router had read them (issue 26): a kill -9 mid-run leaves none behind
    import glob
    import tempfile
    assert run.run_id and not glob.glob(os.path.join(tempfile.gettempdir(),
                                                     f"subcdm-{run.run_id}-*"))


@pytest.mark.timeout(60)
def test_a_robot_dying_during_start_up_fails_the_run_at_once():
    from subcdm.core.config import build
    from subcdm.orchestrator.running.emulator import Emulator
    cfg = build({"strategy": "distributed", "robots": ROBOTS, "seed": 5, "max_time": 60.0})
    assert cfg.emulator.start_timeout_s >= 60
    em = Emulator(cfg)

    def kill_robot_0():
        proc = wait_until(lambda: em.procs.procs.get("agent/0"), 30)
        os.kill(proc.pid, signal.SIGKILL)
    killer = threading.Thread(target=kill_robot_0, daemon=True)
    killer.start()
    t0 = time.monotonic()
    result = em.run()
    elapsed = time.monotonic() - t0
    killer.join(1)
    assert result["status"] == "failed"
    assert "robot 0 with code -9" in result["error"] and "start-up" in result["error"]
    assert result["ticks"] == 0
    assert elapsed < 15, "waited for the start-up limit instead of failing"
    assert not wait_gone(em.run_id, 3.0)
