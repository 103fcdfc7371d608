"""The emulator end to end, with real Zenoh and real OS processes (issue 3,
"What must be shown"): lock-step parity with the in-process engine, 100 robot
processes starting in <= 5 s and leaving nothing behind, kill -9 of a robot
mid-run, and garbage on every key the processes subscribe to."""
from __future__ import annotations

import json
import os
import random
import signal
import time

import pytest
import zenoh

from subcdm.core import protocol as P
from subcdm.agent.controllers import STRATEGIES
from subcdm.core.params import ROLE_DOWN
from subcdm.core.zenoh_session import open_session
from subcdm.core.config import build
from subcdm.orchestrator.running.emulator import Emulator
from subcdm.orchestrator.running.inprocess import InProcessEngine
from conftest import cfg_for, measured
from proctable import processes_with, role_of, wait_gone

# what differs between two runs of the same config by nature, or by engine
VOLATILE = {"wall_time_s", "real_time_factor", "host", "engine"}


def explain(result, log_dir) -> str:
    """The run's error and the tail of every child's log that has anything."""
    lines = [str(result.get("error"))]
    for name in sorted(os.listdir(log_dir)) if os.path.isdir(log_dir) else ():
        with open(os.path.join(log_dir, name), errors="replace") as fh:
            text = fh.read().strip()
        if text:
            lines.append(f"--- {name}:\n{text[-1500:]}")
    return "\n".join(lines)[-6000:]


class ProcessCensus:
    """An observer that reads the process table once, at a given tick."""

    def __init__(self, em, at_tick=0):
        self.em, self.at_tick, self.seen = em, at_tick, None

    def __call__(self, tick, poses, telemetry, monitor):
        if tick == self.at_tick:
            self.seen = processes_with(self.em.run_id)
            self.zygote_pid = self.em.procs.zygote.proc.pid


def assert_no_process_left(em, census):
    n = em.cfg.robots
    roles = sorted(role_of(argv) for argv in census.seen.values())
    # robots are forked from one pre-loaded zygote and carry its command line
    assert roles == ["gate"] + ["subcdm.agent.zygote"] * (n + 1) + ["world"], \
        "the run's processes while it ran"
    zygote = census.zygote_pid
    assert set(census.seen) == {p.pid for p in em.procs.procs.values()} | {zygote}
    left = wait_gone(em.run_id, 0.0)
    assert not left, f"processes of run {em.run_id} left after the run: {left}"
    for pid in census.seen:
        assert not os.path.exists(f"/proc/{pid}"), f"pid {pid} not reaped"


# -- parity ---------------------------------------------------------------------
@pytest.mark.parametrize("strategy", [s if s == "distributed"
                                      else pytest.param(s, marks=pytest.mark.slow)
                                      for s in STRATEGIES])
def test_lockstep_parity_with_the_in_process_engine(strategy, tmp_path):
    cfg = cfg_for(strategy)
    reference = InProcessEngine(cfg).run()
    em = Emulator(cfg, log_dir=str(tmp_path))
    census = ProcessCensus(em, at_tick=5)
    em.observers.append(census)
    result = em.run()
    assert result["status"] == "complete", explain(result, tmp_path)
    assert result["engine"] == "emulator" and result["ticks"] == reference["ticks"]
    assert result["trace_sha256"] == reference["trace_sha256"]
    # ... and so is everything the result derives from the trace; the
    # emulator's event log also has the orchestrator's own lines
    for key, value in reference.items():
        if key not in VOLATILE | {"events"}:
            assert result[key] == value, key
    own = {"run started", "decision reached"}
    assert [e for e in result["events"] if e["text"] not in own] == reference["events"]
    # nothing went wrong on the way
    assert result["lost_robots"] == []
    assert result["late_robot_ticks"] == {"world": 0, "gate": 0}
    d = result["dropped_messages"]
    assert (d["world"], d["gate"], d["orchestrator"], d["agents"]) == ({}, {}, 0, 0)
    assert d["agents_reporting"] == cfg.robots
    assert_no_process_left(em, census)


# -- 100 robot processes ------------------------------------------------------------
@pytest.fixture(scope="module")
def run_of_100(tmp_path_factory):
    """One 100-robot run, 300 ticks, under the faulty-robots scenario (robots
    frozen and resumed by real signals all along), shared by the tests below."""
    log_dir = tmp_path_factory.mktemp("run100")
    from subcdm.orchestrator.experiments.scenarios import apply_scenario
    cfg = apply_scenario(cfg_for("distributed", robots=100, max_time=30.0,
                                 decision={"hold_s": 1000.0}), "faulty-robots")
    em = Emulator(cfg, log_dir=str(log_dir))
    census = ProcessCensus(em, at_tick=0)
    first = {}

    def first_tick(tick, poses, telemetry, monitor):
        if tick == 0:
            first["roles"] = [t.role for t in telemetry]
    em.observers += [census, first_tick]
    t0 = time.perf_counter()
    result = em.run()
    wall = time.perf_counter() - t0
    t = result["timings"]
    measured("100 robots: timings", t)
    measured("100 robots: wall time of the 300-tick run incl. start and stop, s", round(wall, 2))
    return em, census, first, result, log_dir


@pytest.mark.slow
def test_100_robot_processes_start_answer_and_leave_nothing(run_of_100):
    em, census, first, result, log_dir = run_of_100
    assert result["status"] == "complete", explain(result, log_dir)
    assert result["ticks"] == 300
    # every robot up at tick 0 answered it itself (a missing output shows as "down")
    down0 = {r for r, ivs in em.schedule["down"].items() if any(a <= 0 < b for a, b in ivs)}
    assert [r for r, role in enumerate(first["roles"]) if role == ROLE_DOWN] == sorted(down0)
    spells = sum(1 for ivs in em.schedule["down"].values() for a, b in ivs if a < 300)
    assert spells >= 20, "the faults were exercised"
    assert result["late_robot_ticks"]["world"] == 0
    assert result["lost_robots"] == []
    # a 100-robot run under faults is still the in-process engine's run, tick by tick
    assert result["trace_sha256"] == InProcessEngine(em.cfg).run()["trace_sha256"]
    assert_no_process_left(em, census)
    # from the last robot spawned to every robot alive and the first tick
    t = result["timings"]
    assert t["startup_s"] + t["first_tick_s"] <= min(5.0, t["spawn_to_first_tick_s"])


@pytest.mark.slow
def test_100_robot_processes_answer_within_5_s_of_the_first_spawn(run_of_100):
    """The issue's limit for the whole start, as a user waits for it: from the
    first process spawned to the first tick answered by all 100 robots."""
    em, census, first, result, log_dir = run_of_100
    assert result["status"] == "complete", explain(result, log_dir)
    t = result["timings"]["spawn_to_first_tick_s"]
    assert t <= 5.0, (f"100 robot processes took {t} s from the first spawn to the first "
                      f"tick (limit 5 s); {os.cpu_count()} CPUs, load average "
                      f"{os.getloadavg()[0]:.1f}")


# -- kill -9 of a robot --------------------------------------------------------------
@pytest.mark.slow
def test_kill_9_of_a_robot_mid_run(tmp_path):
    cfg = cfg_for("distributed", max_time=30.0)
    victim, kill_tick = 7, 100
    em = Emulator(cfg, log_dir=str(tmp_path))
    census = ProcessCensus(em, at_tick=5)
    kill = {}
    roles = {}

    def killer(tick, poses, telemetry, monitor):
        roles[tick] = telemetry[victim].role
        if tick == kill_tick:
            pid = em.agent_pid(victim)
            kill["time"] = time.time()
            os.kill(pid, signal.SIGKILL)
            kill["pid"] = pid
    em.observers += [census, killer]
    result = em.run()
    # the run went on to the end
    assert result["status"] == "complete", explain(result, tmp_path)
    assert result["ticks"] == cfg.max_ticks
    assert not os.path.exists(f"/proc/{kill['pid']}")
    # the result records it
    lost = result["lost_robots"]
    assert [item["id"] for item in lost] == [victim]
    assert lost[0]["exit_code"] == -signal.SIGKILL
    # (ticks are only >= : the world runs ahead of the orchestrator's observers
    # by however many states are queued, more under load; time is the measure)
    assert lost[0]["tick"] >= kill_tick
    # the gate (which supervises the robots) saw it gone (liveliness) within 1 s
    latency = {}
    for who in ("gate",):
        seen = result["lost_seen_by"][who]
        assert [item["id"] for item in seen] == [victim], (who, result["lost_seen_by"])
        latency[who] = seen[0]["time"] - kill["time"]
        assert 0.0 <= latency[who] < 1.0, (who, latency[who])
    measured("kill -9 detection latency, s", {k: round(v, 4) for k, v in latency.items()})
    # from then on it is counted down, to the end
    gate_tick = result["lost_seen_by"]["gate"][0]["tick"]
    assert gate_tick >= kill_tick
    assert all(roles[t] != ROLE_DOWN for t in range(kill_tick))
    assert all(roles[t] == ROLE_DOWN for t in range(gate_tick + 1, cfg.max_ticks))
    assert result["robots_down_per_s"][-1] == 1
    assert_no_process_left(em, census)


# -- garbage on every key ---------------------------------------------------------------
class Garbage:
    """Publishes malformed, stale, mis-addressed and spoofed messages on every
    key the world, the gate, the agents and the orchestrator subscribe to, and
    counts how many each receiver must drop. Nothing here is a well-formed
    message that a receiver could take for a real one (that would be
    impersonation, which an unauthenticated bus cannot tell apart)."""

    VICTIM = 3          # the robot whose keys get the garbage

    def __init__(self, em):
        self.em = em
        self.run = em.run_id
        self.n = em.cfg.robots
        self.max_ticks = em.cfg.max_ticks
        self.rng = random.Random(99)
        self.session = None
        self.tokens = []
        self.expected = {"world": 0, "gate": 0, "orchestrator": 0, "agent": 0, "agents": 0}
        self.sent = 0

    # -- building blocks
    def valid(self, mtype, at, **over):
        body = {
            "in": dict(g=[0.5] * 4, p=[0.0] * 24, m=[]),
            "out": dict(id=self.VICTIM, w=[0.1, 0.1], tel=[0, 1, 1, 0.5, None],
                        b={"o": 1, "d": 1}),
            "frame": dict(poses=[1.0, 1.0, 0.0] * self.n, g=[[0.5] * 4] * self.n, p=[],
                          down=[]),
            "commands": dict(w=[[0.1, 0.1]] * self.n, tel=[[0, 1, 1, 0.5, None]] * self.n,
                             late=[]),
            "state": dict(poses=[1.0, 1.0, 0.0] * self.n,
                          tel=[[0, 1, 1, 0.5, None]] * self.n, late=[]),
            "status": dict(kind="world", status="finished"),
            "ctl": dict(op="stop"),
        }[mtype]
        msg = dict(body, v=P.VERSION, t=mtype, run=self.run, tick=at)
        msg.update(over)
        return json.dumps(msg).encode()       # NaN / Infinity as Python's json writes them

    def header_garbage(self, mtype, tick):
        """Not a message of this run and version: every receiver drops these."""
        r = self.rng
        out = [r.randbytes(k) for k in (0, 1, 7, 64, 300)] + [r.randbytes(65536)]
        out += [b"\xff\xfe\xfd", b"[" * 100_000, b"{" * 3 + b"}", b"null", b"[1,2,3]", b'"out"',
                b"42", b"NaN", "é".encode("latin-1")]
        other = "in" if mtype != "in" else "out"
        out += [self.valid(mtype, tick, v=2), self.valid(mtype, tick, v="1"),
                self.valid(mtype, tick, v=True), self.valid(mtype, tick, v=None),
                self.valid(mtype, tick, run="someone-elses-run"),
                self.valid(mtype, tick, run=self.run + "x"),
                self.valid(mtype, tick, t=other), self.valid(mtype, tick, t=None),
                self.valid(mtype, tick, tick=-1), self.valid(mtype, tick, tick="5"),
                self.valid(mtype, tick, tick=5.5), self.valid(mtype, tick, tick=True),
                self.valid(mtype, tick, tick=None)]
        return out

    def wrong_ticks(self, mtype, now, stale=True):
        """Well formed, but for a tick long past or after the run's end."""
        out = [self.valid(mtype, self.max_ticks + 1000), self.valid(mtype, 10 ** 12)]
        if stale:
            out += [self.valid(mtype, 0), self.valid(mtype, now - 40)]
        return out

    def put(self, key, payloads, *receivers):
        for data in payloads:
            self.session.put(key, data, congestion_control=zenoh.CongestionControl.BLOCK)
            self.sent += 1
            for r in receivers:
                self.expected[r] += 1

    # -- the injection, from an observer
    # the observer runs in the orchestrator, which may lag the lock-stepped
    # world by a few hundred ticks on a loaded machine: the last batch goes out
    # at tick 100 of 600, so it reaches every receiver before the run ends
    def __call__(self, tick, poses, telemetry, monitor):
        if tick in (60, 100):
            self.inject(tick)
        if tick == 60:
            self.declare_tokens()
        if tick == 100:
            for token in self.tokens:
                token.undeclare()

    def declare_tokens(self):
        live = self.session.liveliness()
        # (not a second token on a real robot's key: that is impersonation, and
        # Zenoh's merging of equal tokens was seen to let one subscriber in ~15
        # runs see the robot leave when the copy was undeclared)
        for kind, ident in (("agent", 999), ("agent", "abc"), ("agent", -1), ("agent", self.n),
                            ("agent", "3x"), ("world", 7), ("gate", "x"), ("recorder", 0)):
            self.tokens.append(live.declare_token(P.alive_key(self.run, kind, ident)))

    def inject(self, now):
        if self.session is None:
            self.session = open_session(mode="client", connect=[self.em.endpoint])
        run, v = self.run, self.VICTIM
        near = [now + k for k in range(0, 6)]      # around the world's current tick
        rk = lambda rid, ch: P.robot_key(run, rid, ch)   # noqa: E731

        # world: gate/commands
        n = self.n
        commands_bad = [self.valid("commands", t, **over) for t in near for over in (
            dict(w=[[0.1, 0.1]] * (n - 1)), dict(tel=[None] * n), dict(w=[None] * n),
            dict(w=[["fast", "slow"]] * n), dict(w=[[float("nan"), 0.0]] * n),
            dict(tel=[[0, 1]] * n), dict(tel=[[7, 1, 1, 0.5, None]] * n), dict(late=["x"]),
            dict(late=[n]), dict(w="all"))]
        self.put(P.key(run, "gate/commands"), self.header_garbage("commands", now + 1), "world")
        self.put(P.key(run, "gate/commands"),
                 commands_bad + self.wrong_ticks("commands", now), "world")

        # gate: robot/*/out and world/frame
        out_bad = [self.valid("out", t, **over) for t in near for over in (
            dict(id=v + 1),                                    # spoofed sender
            dict(id=str(v)), dict(id=True), dict(id=None),
            dict(w=[0.1]), dict(w=["fast", "slow"]), dict(w=[True, False]), dict(w="0.1,0.1"),
            dict(w=[float("nan"), 0.0]), dict(w=[float("inf"), 0.0]),
            dict(tel=[0, 1]), dict(tel=["0", 1, 1, 0.5, None]), dict(tel=[7, 1, 1, 0.5, None]),
            dict(tel=[0, 9, 1, 0.5, None]), dict(tel=[0, 1, 1, "high", None]),
            dict(tel=[0, 1, 1, 0.5, 5]), dict(tel=None),
            dict(b=[1, 2]), dict(b="hello"), dict(b=5), dict(b=True))]
        self.put(rk(v, "out"), self.header_garbage("out", now + 1), "gate")
        self.put(rk(v, "out"), out_bad + self.wrong_ticks("out", now), "gate")
        self.put(rk(999, "out"), [self.valid("out", t, id=999) for t in near], "gate")
        self.put(rk(-1, "out"), [self.valid("out", t, id=-1) for t in near], "gate")
        self.put(rk("abc", "out"), [self.valid("out", now + 1)], "gate")
        m = 3 * n
        frame_bad = [self.valid("frame", t, **over) for t in near for over in (
            dict(poses=[1.0, 2.0]), dict(poses=[1.0] * (m + 1)), dict(poses=["x"] * m),
            dict(poses=["1.0"] * m), dict(poses=[True] * m), dict(poses=[float("nan")] * m),
            dict(poses=[[1.0, 1.0, 0.0]] * n), dict(g=[[0.5] * 4] * (n - 1)),
            dict(g=[[0.5] * 3] * n), dict(p=[[n, [0.5] * 24]]), dict(p=[[0, [0.5] * 23]]),
            dict(down=["a"]), dict(down=[1.5]), dict(down=[n]), dict(down=[[1]]),
            dict(down="all"), dict(poses=None))]
        self.put(P.key(run, "world/frame"), self.header_garbage("frame", now + 1), "gate")
        self.put(P.key(run, "world/frame"), frame_bad + self.wrong_ticks("frame", now), "gate")

        # agent 3: robot/3/in
        in_bad = [self.valid("in", t, **over) for t in near for over in (
            dict(g=[0.5] * 3), dict(p=[0.0] * 23), dict(g=["white"] * 4),
            dict(p=[None] * 24), dict(g=[True] * 4), dict(g=[float("nan")] * 4),
            dict(p=[float("-inf")] * 24), dict(g=None),
            dict(m=[[4, 0.5, 0.1]]), dict(m=[[4, "near", 0.1, {"o": 1}]]),
            dict(m=[["4", 0.5, 0.1, {"o": 1}]]), dict(m=[[4, 0.5, 0.1, "o=1"]]),
            dict(m=[[4, float("nan"), 0.1, {"o": 1}]]), dict(m=[4, 5]), dict(m={"4": 1}))]
        self.put(rk(v, "in"), self.header_garbage("in", now + 1), "agent")
        self.put(rk(v, "in"), in_bad + self.wrong_ticks("in", now), "agent")

        # well-formed messages on wildcard keys: Zenoh hands them to every
        # matching subscriber with the wildcard as their key (one put could
        # reach every robot, every run); each receiver drops and counts them
        self.put(rk("*", "out"), [self.valid("out", now + 1)], "gate")
        self.put(rk("*", "in"), [self.valid("in", now + 1)], "agents")
        self.put("subcdm/*/ctl", [self.valid("ctl", now)], "world", "gate", "agents")

        # ctl: world, gate and every agent
        ctl_bad = (self.header_garbage("ctl", now)
                   + [self.valid("ctl", now, op=op) for op in ("explode", "", "STOP", 5, None)])
        self.put(P.key(run, "ctl"), ctl_bad, "world", "gate", "agents")

        # the orchestrator: world/state, world|gate/status, robot/*/status
        state_bad = [self.valid("state", t, **over) for t in near for over in (
            dict(poses=[1.0]), dict(poses=["1.0"] * (3 * self.n)),
            dict(tel=[[0, 1, 1, 0.5, None]]), dict(tel=[[0, 1]] * self.n),
            dict(tel=[None] * self.n), dict(tel=[[0, 1, 1, "0.5", None]] * self.n),
            dict(tel=[[3, 1, 1, 0.5, None]] * self.n), dict(late=["x"]))]
        self.put(P.key(run, "world/state"),
                 self.header_garbage("state", now + 1) + state_bad
                 + self.wrong_ticks("state", now), "orchestrator")
        for name in ("world/status", "gate/status"):
            self.put(P.key(run, name), self.header_garbage("status", now), "orchestrator")
        self.put(rk(v, "status"), self.header_garbage("status", now)
                 + [self.valid("status", now, kind="agent", id=v + 1, dropped=0),
                    self.valid("status", now, kind="agent", id=v, dropped="many")],
                 "orchestrator")

    def close(self):
        if self.session is not None:
            self.session.close()


@pytest.mark.slow   # (fast tier under 3 min: the slow tier runs it in CI)
def test_garbage_on_every_key_is_dropped_counted_and_changes_nothing(tmp_path):
    cfg = cfg_for("distributed", max_time=60.0)
    clean = InProcessEngine(cfg).run()
    # no authentication: this is about what the receivers do with whatever
    # reaches them (tests/test_security.py: what the router lets through)
    em = Emulator(cfg, log_dir=str(tmp_path), secure=False)
    census = ProcessCensus(em, at_tick=5)
    garbage = Garbage(em)
    em.observers += [census, garbage]
    try:
        result = em.run()
    finally:
        garbage.close()
    exp = garbage.expected
    measured("garbage messages sent", {"total": garbage.sent, **exp})
    assert exp["world"] > 100 and exp["gate"] > 100 and exp["agent"] > 100
    # no crash, and the run is the clean run, tick by tick
    assert result["status"] == "complete", explain(result, tmp_path)
    assert result["ticks"] == cfg.max_ticks
    assert result["trace_sha256"] == clean["trace_sha256"]
    for key in ("decision", "decision_time_s", "dm_robots_per_s", "white_share_all_per_s"):
        assert result[key] == clean[key], key
    assert result["late_robot_ticks"] == {"world": 0, "gate": 0}
    # dropped and counted, each message exactly once by each receiver
    d = result["dropped_messages"]
    measured("dropped_messages", d)
    context = (d, result["lost_seen_by"], result["late_robot_ticks"])
    assert sum(d["world"].values()) == exp["world"], context
    assert sum(d["gate"].values()) == exp["gate"], context
    assert d["orchestrator"] == exp["orchestrator"]
    assert d["agents_reporting"] == cfg.robots
    by_robot = {str(r): exp["agents"] for r in range(cfg.robots)}
    by_robot[str(Garbage.VICTIM)] += exp["agent"]
    assert d["agents_by_robot"] == by_robot
    assert d["agents"] == sum(by_robot.values())
    # (which of stale / future / unexpected a near-tick message to robot 999
    # gets depends on timing; these three kinds are always there)
    for reason in ("malformed", "stale", "future", "wildcard"):
        assert d["world"].get(reason) and d["gate"].get(reason), reason
    # foreign liveliness tokens are nobody's robot: nothing was taken as lost
    assert result["lost_robots"] == []
    assert result["lost_seen_by"] == {"gate": []}
    assert_no_process_left(em, census)


# -- the real-time clock ----------------------------------------------------------------
@pytest.mark.slow
def test_realtime_clock_at_speed_1_with_100_robots(tmp_path):
    """10 ticks/s of wall time with 100 robot processes: paced (the run takes
    its simulated time), and next to no robot misses its slot (late robot-ticks
    are counted; lock-step runs several times faster, so speed 1 leaves room).
    Faster speeds: benchmarks/bench_emulator.py --clock realtime --speed N."""
    cfg = build({"emulator": {"clock": "realtime", "speed": 1.0}},
                base=cfg_for("distributed", robots=100, max_time=15.0,
                             decision={"hold_s": 1000.0}))
    t0 = time.perf_counter()
    result = Emulator(cfg, log_dir=str(tmp_path)).run()
    wall = time.perf_counter() - t0
    assert result["status"] == "complete", explain(result, tmp_path)
    assert result["ticks"] == cfg.max_ticks
    run_s = result["wall_time_s"] - result["timings"]["startup_s"]
    late = result["late_robot_ticks"]["gate"]
    measured("real time, speed 1, 100 robots, 150 ticks",
             {"wall_s": round(wall, 2), "late_robot_ticks": late,
              "load": round(os.getloadavg()[0], 1)})
    assert run_s >= 0.95 * cfg.max_time, "paced by the wall clock, not faster"
    assert late <= 0.005 * cfg.robots * cfg.max_ticks, f"{late} late robot-ticks"
