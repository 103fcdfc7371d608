"""Who is lost, and who came back, is the gate's to say (world/gate_node.py
Membership): the orchestrator's result (lost_robots, lost_robot_outcomes,
rejoined_robots) carries the gate's reports and its final status's ``back``,
and keeps no rule of its own (orchestrator/running/external.py)."""
from __future__ import annotations

import threading

import zenoh

from subcdm.world.gate_node import Membership

Kind = zenoh.SampleKind


class Sample:                    # what on_alive reads of a liveliness sample
    def __init__(self, rid, kind):
        self.key_expr, self.kind = f"subcdm/r/alive/agent/{rid}", kind


def started(n=3, schedule=None, crashes=()):
    m = Membership(n, threading.Condition(), schedule or {}, list(crashes))
    for r in range(n):
        m.on_alive(Sample(r, Kind.PUT))
    with m.cond:
        assert m.expected(0, [], 0.05, lambda: False) == set(range(n))
    return m


def test_a_lost_robot_whose_token_comes_back_is_recorded_back_once():
    m = started()
    m.on_alive(Sample(1, Kind.DELETE))          # a cut link: out of the schedule
    with m.cond:
        assert m.expected(5, [], 0.05, lambda: False) == {0, 2}
    [report] = m.take_reports()
    assert report["id"] == 1 and not report["returning"]
    m.on_alive(Sample(1, Kind.PUT))             # the link is back
    m.on_alive(Sample(1, Kind.PUT))             # a repeated sample is no second return
    with m.cond:
        assert m.expected(6, [], 0.05, lambda: False) == {0, 1, 2}
    assert [(x["id"], x["tick"]) for x in m.back] == [(1, 5)]


def test_only_a_reported_loss_can_come_back():
    """Controls: a scheduled crash and its respawn is no loss and no return;
    a robot lost twice and back once is back once (still lost at the end)."""
    m = started(schedule={2: [(10, 20)]}, crashes=[(2, 10, 20)])
    with m.cond:
        m.expected(9, [], 0.05, lambda: False)
    m.on_alive(Sample(2, Kind.DELETE))          # its scheduled SIGKILL
    with m.cond:
        m.expected(10, [2], 0.05, lambda: False)
    m.on_alive(Sample(2, Kind.PUT))             # its respawn
    with m.cond:
        assert m.expected(20, [], 0.05, lambda: False) == {0, 1, 2}
    assert m.take_reports() == [] and m.back == []
    for tick in (21, 23):
        m.on_alive(Sample(0, Kind.DELETE))
        with m.cond:
            m.expected(tick, [], 0.05, lambda: False)
        if tick == 21:
            m.on_alive(Sample(0, Kind.PUT))
    assert [x["id"] for x in m.take_reports()] == [0, 0]
    assert [x["id"] for x in m.back] == [0]


def test_a_respawn_that_joins_and_dies_during_its_return_wait_is_one_loss():
    """The crash scenario's respawn reaches the router and is killed while the
    gate waits at its return tick (under load the orchestrator trails the gate,
    so the kill lands there): one report, the return's, saying what happened;
    not a second "out of the fault schedule" loss nor "never reached the router"
    (seen in the emulator: tests/test_faults.py's never-rejoins run under load)."""
    m = started(schedule={2: [(10, 20)]}, crashes=[(2, 10, 20)])
    with m.cond:
        m.expected(10, [2], 0.05, lambda: False)
    m.on_alive(Sample(2, Kind.DELETE))          # its scheduled SIGKILL (the gate at tick 10)
    got = {}

    def return_tick():
        with m.cond:
            got["ready"] = m.expected(20, [], 1.0, lambda: False)
    t = threading.Thread(target=return_tick)
    t.start()
    import time
    time.sleep(0.2)                             # the gate is waiting at tick 20
    m.on_alive(Sample(2, Kind.PUT))             # the respawn's token ...
    m.on_alive(Sample(2, Kind.DELETE))          # ... and its SIGKILL, before the gate woke
    t.join(5)
    assert got["ready"] == {0, 1}
    [report] = m.take_reports()
    assert report["id"] == 2 and report["returning"] and report["tick"] == 20
    assert "reached the router, then its link ended" in report["reason"], report["reason"]
    # control: a robot that returned and dies after its return is a loss of its own
    m2 = started(schedule={2: [(10, 20)]}, crashes=[(2, 10, 20)])
    with m2.cond:
        m2.expected(10, [2], 0.05, lambda: False)
    m2.on_alive(Sample(2, Kind.DELETE))
    m2.on_alive(Sample(2, Kind.PUT))
    with m2.cond:
        assert m2.expected(20, [], 0.5, lambda: False) == {0, 1, 2}
    m2.on_alive(Sample(2, Kind.DELETE))
    [report] = m2.take_reports()
    assert not report["returning"] and "out of the fault schedule" in report["reason"]
