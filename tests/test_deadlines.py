"""Issue 26: every wait has a deadline, every signal is honoured, and a
strategy's run-time error ends the run at once (High 3 and 4).

Real processes throughout: ``subcdm run`` in its own session (under
``timeout 30``), a real Zenoh router (``subcdm.orchestrator.deployment.router``, with
a usrpwd dictionary where it must authenticate), and a plugin
(tests/plugins/faulty_strategy.py) that goes wrong at robot 3 from tick 200.
"""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest

from conftest import measured
from subcdm.core.config import build
from subcdm.orchestrator.running.emulator import Emulator
from subcdm.orchestrator.running.inprocess import InProcessEngine
from proctable import descendants_of, processes_with, wait_gone, wait_until

HERE = os.path.dirname(os.path.abspath(__file__))
PLUGINS = os.path.join(HERE, "plugins")
FAULTY = "faulty_strategy:Faulty"
SLOW_START = "slow_start_strategy:SlowStart"
SUBCDM = os.path.join(os.path.dirname(sys.executable), "subcdm")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Router:
    """``python -m subcdm.orchestrator.deployment.router`` on a free loopback port."""

    def __init__(self, tmp_path, dictionary=None):
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        args = [sys.executable, "-m", "subcdm.orchestrator.deployment.router", "--listen", self.endpoint]
        if dictionary:
            path = tmp_path / "router-dict.txt"
            path.write_text("".join(f"{u}:{p}\n" for u, p in dictionary.items()))
            args += ["--dictionary", str(path)]
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        line = self.proc.stdout.readline().decode()
        assert line.startswith("ready"), line

    def stop(self):
        self.proc.terminate()
        try:
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


@pytest.fixture
def router(tmp_path):
    made = []

    def start(dictionary=None):
        made.append(Router(tmp_path, dictionary))
        return made[-1]
    yield start
    for r in made:
        r.stop()


class Cli:
    """``timeout 30 subcdm run ...`` in its own session, output drained."""

    def __init__(self, args, cwd, env=None):
        self.proc = subprocess.Popen(["timeout", "30", SUBCDM, "run", *args],
                                     stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, start_new_session=True,
                                     cwd=str(cwd), env=env)
        self.t0 = time.monotonic()
        self.err_chunks, self.out_chunks = [], []
        self.readers = [threading.Thread(target=self._drain, args=(fh, buf), daemon=True)
                        for fh, buf in ((self.proc.stderr, self.err_chunks),
                                        (self.proc.stdout, self.out_chunks))]
        for t in self.readers:
            t.start()

    @staticmethod
    def _drain(fh, buf):
        for chunk in iter(lambda: fh.read1(4096), b""):
            buf.append(chunk)

    def err(self):
        if self.proc.poll() is not None:      # the last lines may still be in the pipe
            for t in self.readers:
                t.join(10)
        return b"".join(self.err_chunks).decode(errors="replace")

    def subcdm_pid(self):
        """The subcdm process (timeout's child)."""
        kids = wait_until(lambda: [p for p, a in descendants_of(self.proc.pid).items()
                                   if any(x.endswith("subcdm") for x in a)], 20)
        assert kids, self.err()
        return kids[0]

    def wait(self, limit):
        code = self.proc.wait(limit)
        for t in self.readers:
            t.join(5)
        return code

    def kill(self):
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(5)


@pytest.fixture
def cli(tmp_path):
    runs = []

    def start(*args, env=None):
        runs.append(Cli([*args, "--out", str(tmp_path / "out"), "--no-rrd"], tmp_path, env))
        return runs[-1]
    yield start
    for run in runs:
        run.kill()


def refused_run(run, start_timeout, *needles):
    code = run.wait(40)
    elapsed = time.monotonic() - run.t0
    err = run.err().strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in err, err
    return elapsed


@pytest.mark.slow   # (fast tier under 3 min: the slow tier runs it in CI)
@pytest.mark.timeout(60)
def test_an_unreachable_router_is_a_one_line_error_within_the_start_timeout(cli, tmp_path):
    port = free_port()            # bound and released: nothing listens there
    # --trace: a run that never started leaves no (empty) trace file either
    run = cli("--robots", "10", "--max-time", "5", "--connect", f"tcp/127.0.0.1:{port}",
              "--start-timeout", "5", "--trace")
    elapsed = refused_run(run, 5, f"--connect tcp/127.0.0.1:{port}", "within 5 s",
                          "nothing accepts connections")
    measured("unreachable router, --start-timeout 5: exit 2 after, s", round(elapsed, 2))
    assert elapsed < 5 + 10          # the deadline plus the interpreter's start-up
    assert not (tmp_path / "out").exists() or not os.listdir(tmp_path / "out")


@pytest.mark.slow          # 6 s; the fast tier keeps the unreachable router
@pytest.mark.timeout(60)
def test_wrong_credentials_against_an_authenticating_router(cli, router, tmp_path):
    r = router({"orchestrator": "the-right-one"})
    creds = tmp_path / "mine.txt"
    creds.write_text("orchestrator:a-wrong-one\n")
    env = dict(os.environ, SUBCDM_CREDENTIALS=str(creds))
    run = cli("--robots", "10", "--max-time", "5", "--connect", r.endpoint,
              "--start-timeout", "5", env=env)
    elapsed = refused_run(run, 5, r.endpoint, "refused this process's session",
                          "user 'orchestrator'", "credentials")
    measured("wrong credentials, --start-timeout 5: exit 2 after, s", round(elapsed, 2))
    assert elapsed < 5 + 10
    # the negative control: the right password gets a session from the same router
    from subcdm.core.zenoh_session import open_session
    s = open_session(mode="client", connect=[r.endpoint], user="orchestrator",
                     password="the-right-one", connect_timeout=5)
    s.close()


def phase_connecting(cli, router, tmp_path):
    run = cli("--robots", "10", "--max-time", "5", "--connect", f"tcp/127.0.0.1:{free_port()}",
              "--start-timeout", "60", "--name", "phase")
    pid = run.subcdm_pid()
    time.sleep(4.0)               # its imports done, in the connect wait (60 s)
    return run, pid, None


def phase_starting_robots(cli, router, tmp_path):
    # robot 5 takes 60 s to build its controller (tests/plugins/slow_start_strategy.py),
    # so the run is held in start-up, the others up, until the signal: no race
    # with a fast start-up (which once let the first ticks run before it)
    cfg = tmp_path / "slow-start.toml"
    cfg.write_text(f'[strategy]\nname = "{SLOW_START}"\n')
    stamp = tmp_path / "held"
    run = cli("--config", str(cfg), "--robots", "60", "--max-time", "60", "--start-timeout", "60",
              "--name", "phase",
              env=dict(os.environ, PYTHONPATH=PLUGINS, SLOW_START_STAMP=str(stamp)))
    pid = run.subcdm_pid()
    assert wait_until(stamp.exists, 20), run.err()
    held = int(stamp.read_text())
    assert held in descendants_of(pid), run.err()        # a robot of this run
    return run, pid, "starting"


def phase_waiting_for_the_world(cli, router, tmp_path):
    r = router()
    run = cli("--robots", "10", "--max-time", "60", "--start-timeout", "60", "--name", "phase",
              "--connect", r.endpoint, "--external-world", "--run-id", "phase-wait")
    pid = run.subcdm_pid()
    assert wait_until(lambda: sum(1 for a in descendants_of(pid).values()
                                  if "subcdm.agent.zygote" in a) >= 11, 20), run.err()
    time.sleep(1.0)               # the robots up, the world never comes
    return run, pid, None


PHASES = {"connecting": phase_connecting, "starting robots": phase_starting_robots,
          "waiting for the world": phase_waiting_for_the_world}


@pytest.mark.timeout(90)
@pytest.mark.parametrize("sig", ["SIGTERM", pytest.param("SIGINT", marks=pytest.mark.slow)])
@pytest.mark.parametrize("phase", ["connecting",
                                   pytest.param("starting robots", marks=pytest.mark.slow),
                                   pytest.param("waiting for the world", marks=pytest.mark.slow)])
def test_a_signal_in_any_phase_ends_the_run_within_3_s(phase, sig, cli, router, tmp_path):
    """(The running phase: tests/test_lifecycle.py, the same 3 s budget.)"""
    run, pid, _ = PHASES[phase](cli, router, tmp_path)
    below = set(descendants_of(pid))
    t0 = time.monotonic()
    if sig == "SIGINT":
        os.killpg(os.getpgid(pid), signal.SIGINT)       # Ctrl-C: the whole foreground group
    else:
        os.kill(pid, signal.SIGTERM)
    try:
        run.proc.wait(10)
    except subprocess.TimeoutExpired:
        pass
    gone = wait_until(lambda: not (set(descendants_of(pid)) | (below & set(
        int(p) for p in os.listdir("/proc") if p.isdigit()))), 10)
    elapsed = time.monotonic() - t0
    measured(f"{sig} while {phase}: subcdm and its processes gone after, s", round(elapsed, 2))
    assert run.proc.returncode == 130, run.err()
    assert gone, f"left: {descendants_of(pid)}"
    assert elapsed < 3.0
    with open(tmp_path / "out" / "phase.json") as fh:
        result = json.load(fh)
    assert result["status"] == "interrupted" and result["ticks"] == 0
    assert len(result["trace_sha256"]) == 64 and "Traceback" not in run.err()
    if result.get("run_id"):
        assert not processes_with(result["run_id"])


# -- strategy errors at run time --------------------------------------------------

def faulty_cfg(mode="raise", robots=10, max_time=40.0):
    return build({"strategy": {"name": FAULTY, FAULTY: {"mode": mode}}, "robots": robots,
                  "seed": 5, "max_time": max_time, "decision": {"hold_s": 1000.0}})


@pytest.fixture
def faulty_on_path(monkeypatch, tmp_path):
    monkeypatch.syspath_prepend(PLUGINS)
    stamp = tmp_path / "went-wrong"
    monkeypatch.setenv("FAULTY_STAMP", str(stamp))
    return stamp


def assert_names_it(result, error):
    assert result["status"] == "failed"
    assert result["ticks"] == 200, result["ticks"]
    assert result["error"].startswith(f"strategy {FAULTY!r} failed at robot 3, tick 200: ")
    assert error in result["error"] and "\n" not in result["error"]
    assert {"tick": 200, "text": result["error"]} in result["events"]
    from subcdm.orchestrator.observing.results import REQUIRED_KEYS
    assert not [k for k in REQUIRED_KEYS if k not in result]


IN_PROCESS_CASES = {
    "raise": "RuntimeError: the member's vote table is empty (robot 3)",
    "telemetry": "tel must be [opinion 0/1",
    "wheels": "w must be two finite numbers",
    "broadcast": "'zz' is not in BROADCAST_FIELDS",
    "type": "step returned tuple, not subcdm.core.messages.Output",
}


@pytest.mark.parametrize("mode", list(IN_PROCESS_CASES))
def test_a_strategy_error_ends_an_in_process_run_naming_it(mode, faulty_on_path):
    engine = InProcessEngine(faulty_cfg(mode))
    result = engine.run()
    assert_names_it(result, IN_PROCESS_CASES[mode])
    went_wrong = float(faulty_on_path.read_text())
    measured(f"in-process, {mode} at tick 200: run over after, s",
             round(time.time() - went_wrong, 3))
    assert time.time() - went_wrong < 1.0


def test_the_in_process_check_passes_a_good_strategy(faulty_on_path):
    """The negative control: the same plugin with no robot going wrong."""
    cfg = build({"strategy": {"name": FAULTY, FAULTY: {"fail_robot": 99}}, "robots": 10,
                 "seed": 5, "max_time": 30.0, "decision": {"hold_s": 1000.0}})
    result = InProcessEngine(cfg).run()
    assert result["status"] == "complete" and result["ticks"] == 300 and "error" not in result


@pytest.mark.timeout(90)
@pytest.mark.parametrize("mode", ["raise", pytest.param("telemetry", marks=pytest.mark.slow),
                                  pytest.param("broadcast", marks=pytest.mark.slow)])
def test_a_strategy_error_ends_an_emulator_run_within_a_second(mode, faulty_on_path, tmp_path):
    """10 robot processes on the secure embedded router (so the ACL lets a
    robot report on its status key); the same error as in-process, every
    process gone within a second or so of the tick it went wrong at."""
    em = Emulator(faulty_cfg(mode), log_dir=str(tmp_path / "logs"))
    result = em.run()
    t_end = time.time()
    left = wait_gone(em.run_id, 3.0)
    went_wrong = float(faulty_on_path.read_text())
    measured(f"emulator, {mode} at tick 200: run over and every process stopped after, s",
             round(t_end - went_wrong, 3))
    assert_names_it(result, IN_PROCESS_CASES[mode])
    assert result["security"]["access_control"] is True
    assert not left
    assert t_end - went_wrong < 2.5       # report (ms) + the stop: SIGTERM, 1 s grace
    reference = InProcessEngine(faulty_cfg(mode)).run()
    assert reference["error"] == result["error"]


@pytest.mark.timeout(90)
def test_a_stop_just_after_a_strategy_error_still_fails_the_run_naming_it(faulty_on_path):
    """Ctrl-C or SIGTERM while a robot's report of its error is on its way:
    the run failed at tick 200 all the same, and says so (found by the probe
    of issue 26: status 'interrupted', exit 130, the error nowhere)."""
    stop = threading.Event()

    def watch():        # the stop the moment the robot goes wrong (its stamp)
        end = time.monotonic() + 80
        while not faulty_on_path.exists() and time.monotonic() < end:
            time.sleep(0.001)
        stop.set()
    threading.Thread(target=watch, daemon=True).start()
    result = Emulator(faulty_cfg(), stop=stop).run()
    assert faulty_on_path.exists() and stop.is_set()
    assert_names_it(result, IN_PROCESS_CASES["raise"])


@pytest.mark.slow
@pytest.mark.timeout(60)
def test_a_strategy_error_in_subcdm_run_and_simulate_is_exit_1_naming_it(tmp_path):
    env = dict(os.environ, PYTHONPATH=PLUGINS)
    cfg = tmp_path / "faulty.toml"
    cfg.write_text(f'robots = 10\nseed = 5\nmax_time = 40.0\n[strategy]\nname = "{FAULTY}"\n')
    for cmd in ("simulate", "run"):
        p = subprocess.run(["timeout", "30", SUBCDM, cmd, "--config", str(cfg), "--quiet",
                            "--no-rrd", "--out", str(tmp_path / cmd)], env=env,
                           capture_output=True, text=True, timeout=40)
        assert p.returncode == 1, p.stderr
        assert f"strategy {FAULTY!r} failed at robot 3, tick 200: RuntimeError" in p.stderr
        [name] = [n for n in os.listdir(tmp_path / cmd) if n.endswith(".json")]
        with open(tmp_path / cmd / name) as fh:
            assert json.load(fh)["status"] == "failed"
