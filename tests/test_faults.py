"""Faults that really happen (issue 13, item 3): a scheduled freeze is a real
SIGSTOP, seen in the process table (/proc/PID/stat state ``T``) during the
freeze and not before or after; a fault that cannot be injected (the process
is gone) is reported, not skipped in silence."""
from __future__ import annotations

import os
import signal
import time

import pytest

from subcdm.core.config import build, load
from subcdm.core.faults import fault_schedule
from subcdm.core.run_plan import RunPlan
from subcdm.orchestrator.running.emulator import Emulator
from subcdm.orchestrator.running.fault_injection import RESUME_EARLY_TICKS, FaultInjector
from subcdm.orchestrator.running.processes import ProcessGroup

from conftest import state_of


def test_a_scheduled_freeze_stops_the_robot_process_in_the_process_table():
    cfg = build({"faults": {"malfunction_prob": 0.5, "malfunction_window_s": 4.0,
                            "malfunction_min_s": 3.0, "malfunction_max_s": 4.0}},
                base=load(None, {"strategy": "swarm", "robots": 8, "seed": 11,
                                 "max_time": 14.0}))
    down = fault_schedule(cfg)["down"]
    assert down and len(down) < cfg.robots, "the seed must freeze some robots, not all"
    em = Emulator(cfg)
    frozen = {rid: set() for rid in range(cfg.robots)}
    edges = {rid: set() for rid in range(cfg.robots)}
    for rid, ivs in down.items():
        for a, b in ivs:
            # SIGSTOP once tick a-1 is seen, SIGCONT once the tick before the
            # early resume is (orchestrator/running/fault_injection.py)
            frozen[rid] |= set(range(a, max(a, b - RESUME_EARLY_TICKS)))
            # the signal goes out while its tick is being observed: that tick
            # (and the one after a SIGCONT) may see either state
            edges[rid] |= {t + d for t in (a - 1, max(a, b - RESUME_EARLY_TICKS) - 1)
                           for d in (0, 1)}
    states = {}                       # observed tick -> {robot: state letter}

    def read_proc(tick, poses, telemetry, monitor):
        # Observed ticks can come in a burst (the world runs ahead of the
        # orchestrator), microseconds after a signal: allow the kernel up to
        # 0.5 s to deliver it before taking the state.
        seen = {}
        for rid in range(cfg.robots):
            pid, want = em.agent_pid(rid), tick in frozen[rid]
            deadline = time.monotonic() + (0.0 if tick in edges[rid] else 0.5)
            while (state_of(pid) == "T") != want and time.monotonic() < deadline:
                time.sleep(0.002)
            seen[rid] = state_of(pid)
        states[tick] = seen
    em.observers.append(read_proc)
    result = em.run()
    assert result["status"] == "complete", result.get("error")
    assert len(states) == cfg.max_ticks
    for rid in range(cfg.robots):
        for tick, seen in states.items():
            if tick in edges[rid]:
                continue
            expected = "T" if tick in frozen[rid] else "not T"
            got = seen[rid]
            assert (got == "T") == (tick in frozen[rid]), \
                f"robot {rid} at tick {tick}: state {got}, expected {expected}"
            assert got is not None and got != "Z", f"robot {rid} gone at tick {tick}"
    # the frozen ticks were seen at all (the check above is not vacuous): every
    # one but the two of each spell that are edges (a, and the tick before the
    # resume), which a loaded machine may see either way
    seen_t = sum(1 for s in states.values() for v in s.values() if v == "T")
    assert seen_t >= sum(max(0, b - RESUME_EARLY_TICKS - a - 2)
                         for ivs in down.values() for a, b in ivs)


def _exited_child(group: ProcessGroup, name: str):
    proc = group.spawn(name, "this", [])        # ``python -m this`` prints and exits 0
    proc.wait(30)
    return proc


def test_signal_reports_a_missing_process():
    group = ProcessGroup()
    try:
        with pytest.raises(ProcessLookupError, match="no process 'agent/3'"):
            group.signal("agent/3", signal.SIGSTOP)
        proc = _exited_child(group, "agent/4")
        with pytest.raises(ProcessLookupError, match=rf"'agent/4' \(pid {proc.pid}\) is gone "
                                                     r"\(exit code 0\)"):
            group.signal("agent/4", signal.SIGSTOP)
        live = group.spawn("agent/5", "http.server", ["--bind", "127.0.0.1", "0"])
        group.signal("agent/5", signal.SIGSTOP)           # a live one is signalled
        deadline = time.monotonic() + 5
        while state_of(live.pid) != "T" and time.monotonic() < deadline:
            time.sleep(0.01)
        assert state_of(live.pid) == "T"
    finally:
        group.stop_all()


def test_a_fault_on_a_gone_process_is_an_event():
    """The injector, with the real ProcessGroup's signal: a robot whose process
    is gone by its freeze gets an event saying the signal was not delivered."""
    group = ProcessGroup()
    try:
        _exited_child(group, "agent/0")
        events = []
        schedule = {"down": {0: [(5, 30)]}, "crashes": []}
        inj = FaultInjector(schedule, lambda rid, sig: group.signal(f"agent/{rid}", sig),
                            lambda rid, life: None, lambda t, text: events.append((t, text)))
        inj.on_tick(40)
    finally:
        group.stop_all()
    assert [t for t, _ in events] == [5, 20]
    assert events[0][1].startswith("robot 0: SIGSTOP not delivered: process 'agent/0'")
    assert "exit code 0" in events[0][1]
    assert events[1][1].startswith("robot 0: SIGCONT not delivered")


def _unscheduled_fault(sig):
    """A real-time run in which robot 3 gets ``kill -STOP`` / ``kill -9`` by
    hand at tick 60 (no schedule knows it): (result, what the test saw)."""
    cfg = build({"emulator": {"clock": "realtime", "speed": 2.0}},
                base=load(None, {"strategy": "swarm", "robots": 8, "seed": 5,
                                 "max_time": 20.0}))
    assert not fault_schedule(cfg)["down"]
    em = Emulator(cfg)
    victim, at = 3, 60
    hit = {}

    def fault(tick, poses, telemetry, monitor):
        if tick == at and not hit:
            pid = em.agent_pid(victim)
            os.kill(pid, getattr(signal, sig))
            hit["pid"], hit["tick"] = pid, tick
            if sig == "SIGSTOP":
                deadline = time.monotonic() + 2
                while state_of(pid) != "T" and time.monotonic() < deadline:
                    time.sleep(0.01)
                hit["state"] = state_of(pid)
    em.observers.append(fault)
    result = em.run()
    assert hit, "the fault was not injected"
    if sig == "SIGSTOP":
        assert hit["state"] == "T"
    return cfg, result, victim, at


@pytest.mark.slow          # each waits out a robot's lease
@pytest.mark.parametrize("sig", ["SIGSTOP", "SIGKILL"])
def test_a_fault_outside_the_schedule_is_noticed_and_survived(sig):
    """Late, then lost through the transport (its lease), and the run goes on."""
    cfg, result, victim, at = _unscheduled_fault(sig)
    assert result["status"] == "complete", result.get("error")
    assert result["ticks"] == cfg.max_ticks, "the run went on to its end"
    if sig == "SIGSTOP":
        # a frozen robot's link stays up until its lease ends: late first;
        # a killed one's closes at once, so it is lost at once
        assert result["late_robot_ticks"]["world"] >= 1, "late before lost"
    [lost] = result["lost_robots"]
    assert lost["id"] == victim and lost["tick"] >= at
    assert result["robots_down_per_s"][-1] == 1


@pytest.mark.slow
def test_a_fault_outside_the_schedule_is_an_event():
    cfg, result, victim, at = _unscheduled_fault("SIGSTOP")
    texts = [e["text"] for e in result["events"] if e["tick"] >= at]
    assert any(f"robot {victim}" in t and "lost" in t for t in texts), texts
    # late first (frozen: its link lives until its lease ends), then lost
    late = [e["tick"] for e in result["events"] if e["text"] == f"robot {victim} late "
            "(no output by the deadline)"]
    lost = [e["tick"] for e in result["events"] if f"robot {victim} lost" in e["text"]]
    assert late and lost and late[0] <= lost[0], result["events"]


# -- respawns that do not rejoin; idle connections on the router (issue 26, High 1) -----
def _crash_cfg(seed=5, crash_at_s=10.0, max_time=20.0):
    """The ``crash`` scenario (5 robots SIGKILLed, respawned 5 s later) on
    the tests' usual 20 robots, crashing at ``crash_at_s`` to keep it short."""
    from conftest import cfg_for
    from subcdm.orchestrator.experiments.scenarios import apply_scenario
    cfg = apply_scenario(cfg_for(robots=20, seed=seed, max_time=max_time), "crash")
    return build({"faults": {"crash_at_s": crash_at_s}}, base=cfg)


@pytest.mark.slow   # (fast tier under 3 min: the slow tier runs it in CI)
def test_a_respawn_that_never_rejoins_fails_the_run_and_names_the_robot():
    """The crash scenario's respawned robot is killed again before its return
    tick (a real SIGKILL: its process never rejoins): the run is not
    "complete"; it fails at the return tick, the robot is lost with the
    reason, and an event says so. (Before issue 26 the gate dropped such a
    robot in silence and the run ended "complete" with a different trace.)"""
    cfg = _crash_cfg()
    [victim, *_] = sorted(rid for rid, _, _ in RunPlan.of(cfg).crashes)
    [(crash, back)] = [(c, b) for rid, c, b in RunPlan.of(cfg).crashes if rid == victim]
    em = Emulator(cfg)
    first = {}

    def kill_the_respawn(tick, poses, telemetry, monitor):
        # the respawn is forked at tick crash - 1; kill that new process
        if crash <= tick < back and "pid" not in first:
            pid = em.agent_pid(victim)
            os.kill(pid, signal.SIGKILL)
            first["pid"] = pid
    em.observers.append(kill_the_respawn)
    result = em.run()
    assert "pid" in first
    assert result["status"] == "failed", result.get("error")
    assert result["error"].startswith(f"robot {victim} did not rejoin: respawned (life 1)")
    assert f"scheduled return at tick {back}" in result["error"]
    lost = [x for x in result["lost_robots"] if x["id"] == victim]
    assert lost and lost[0]["tick"] == back and "respawned" in lost[0]["reason"]
    assert any(e["text"].startswith(f"robot {victim} lost (respawned") for e in result["events"])
    assert result["ticks"] <= back + 2          # it ended there, not at max_ticks
    assert result["ticks"] < cfg.max_ticks
    others = {rid for rid, _, _ in RunPlan.of(cfg).crashes} - {victim}
    assert not {x["id"] for x in result["lost_robots"]} & others, "the others rejoined"


def _idle_connections(em, n, box):
    """An observer: at tick 5 a helper process opens ``n`` idle TCP
    connections to the run's router and keeps them open (reopening any the
    router closes) until the run ends."""
    import subprocess
    import sys

    def hold(tick, poses, telemetry, monitor):
        if tick == 5 and "proc" not in box:
            host, port = em.endpoint.split("/", 1)[1].rsplit(":", 1)
            here = os.path.dirname(os.path.abspath(__file__))
            box["proc"] = subprocess.Popen(
                [sys.executable, os.path.join(here, "idle_clients.py"), host, port, str(n)],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
            box["held"] = box["proc"].stdout.readline().split()
            gate = em.procs.pid("gate")         # the router's process (router = "gate")
            # connect() returns once the kernel has queued a link, before the
            # router accepts it: the most descriptors seen within 3 s
            end, box["router_fds"] = time.monotonic() + 3.0, 0
            while box["router_fds"] < n and time.monotonic() < end:
                box["router_fds"] = max(box["router_fds"], len(os.listdir(f"/proc/{gate}/fd")))
                time.sleep(0.05)
            with open(f"/proc/{gate}/status") as fh:
                box["router_rss_kb"] = next(int(line.split()[1]) for line in fh
                                            if line.startswith("VmRSS:"))
    return hold


@pytest.mark.slow          # 5 s; the fast tier keeps Membership's own test
def test_an_orchestrator_trailing_the_gate_still_kills_and_respawns_in_time():
    """The orchestrator times its faults by the world states it observes,
    which may trail the gate by many ticks: here it stalls 1.5 s at tick 95
    (a slow observer; 2,000 idle connections on the router did the same).
    Before, the world ran past the return tick (150) before the SIGKILL of
    tick 99, the old processes answered as their own respawns, and the run
    failed (every 3 of 3 tries: "the gate never saw 5 crashed robot
    process(es) leave"). Now the gate starts a return tick only once the
    orchestrator says (ctl faults) it has delivered the faults before it:
    the in-process engine's trace, every robot back, none lost."""
    from subcdm.orchestrator.running.inprocess import InProcessEngine
    cfg = _crash_cfg()
    reference = InProcessEngine(cfg).run()
    em = Emulator(cfg)

    def trail(tick, poses, telemetry, monitor):
        if tick == 95:       # the crash's SIGKILLs are due at tick 99
            time.sleep(1.5)
    em.observers.append(trail)
    result = em.run()
    assert result["status"] == "complete", result.get("error")
    assert result["trace_sha256"] == reference["trace_sha256"]
    assert result["lost_robots"] == []


def test_a_respawn_is_not_back_until_its_crashed_process_is_seen_leave():
    """The gate's rule (world/gate_node.py Membership): a robot crashed and
    respawned is expected again only once the killed process's liveliness
    token has gone (a DELETE since the crash) and a token is there again. A
    token that never went is the old life's (the router keeps one token per
    key for both lives if the respawn declares first): not back, and the
    reason says so."""
    import threading

    import zenoh

    from subcdm.world.gate_node import Membership
    Kind = zenoh.SampleKind

    class Sample:                    # what on_alive reads of a liveliness sample
        def __init__(self, rid, kind):
            self.key_expr, self.kind = f"subcdm/r/alive/agent/{rid}", kind

    def run(departed: bool):
        m = Membership(3, threading.Condition(), {1: [(10, 20)]}, [(1, 10, 20)])
        for r in range(3):
            m.on_alive(Sample(r, Kind.PUT))
        with m.cond:
            assert m.expected(9, [], 0.05, lambda: False) == {0, 1, 2}
            m.expected(10, [1], 0.05, lambda: False)
        if departed:
            m.on_alive(Sample(1, Kind.DELETE))
            m.on_alive(Sample(1, Kind.PUT))          # the respawn's token
        with m.cond:
            got = m.expected(20, [], 0.05, lambda: False)
        return got, m.take_reports()
    got, reports = run(departed=True)
    assert got == {0, 1, 2} and reports == []
    got, reports = run(departed=False)               # its token never went
    assert got == {0, 2}
    [report] = reports
    assert report["id"] == 1 and report["tick"] == 20 and report["returning"]
    assert "never seen leave" in report["reason"]


@pytest.mark.slow          # two 20-robot runs and 2,000 sockets
def test_2000_idle_connections_during_a_crash_run_give_the_same_trace():
    """2,000 TCP connections that never handshake (no credentials), held for
    the whole run. With Zenoh's accept_pending (our former 1024) they kept
    every new link out and the respawned robots rejoined 12 s late: a
    different trace, "complete". Then, with the respawns getting in, in about
    half the runs the SIGKILLs came 50-90 gate ticks late (the orchestrator
    trailed the gate; the observer that opens the 2,000 blocks it ~1 s),
    after the return tick, and the run failed (the gate never saw them
    leave). Now the same trace as the in-process engine every time."""
    from conftest import measured
    from subcdm.orchestrator.running.inprocess import InProcessEngine
    cfg = _crash_cfg()
    reference = InProcessEngine(cfg).run()
    em = Emulator(cfg)
    box = {}
    em.observers.append(_idle_connections(em, 2000, box))
    t0 = time.monotonic()
    result = em.run()
    wall = time.monotonic() - t0
    box["proc"].stdin.close()
    tail = box["proc"].stdout.read().split()
    box["proc"].wait(10)
    assert box["held"] == ["held", "2000"], box["held"]
    assert box["router_fds"] >= 2000, "the connections reached the router"
    same = result["trace_sha256"] == reference["trace_sha256"]
    assert result["status"] == "complete", result.get("error")
    assert same, "another trace than the in-process engine's"
    assert result["lost_robots"] == []
    measured("2000 idle connections: status, same trace, router fds, RSS, wall s, reopened",
             (result["status"], same, box["router_fds"], f"{box['router_rss_kb'] / 1024:.0f} MB",
              round(wall, 1), tail[1] if tail else None))
