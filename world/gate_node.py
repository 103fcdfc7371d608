"""The range-gate service: the 1 m radio medium between robot processes, and
the clock of the lock-step.

It runs the radio's side of the shared tick (world/rangegate.RangeGate) and
hands each robot its one input and takes its one output. Tick t:
  1. take the world's frame(t) (poses, readings, who is down);
  2. expect every robot that is alive (liveliness) and not down; a return
     tick (a freeze's end, a respawn's return) starts only once the
     orchestrator has delivered the faults before it (ctl ``faults``);
  3. send each expected robot ``in``: its sense(t) and its inbox(t), the
     broadcasts of tick t-1 routed with the poses of tick t-1;
  4. collect ``out`` (wheels, telemetry, broadcast) from every expected robot
     up to the deadline (lock-step: ``deadline_s``; real-time: the end of the
     tick's wall-clock slot); a robot that misses it stands still, is counted
     late and listens but sends nothing this tick;
  5. give the gate the tick's broadcasts (muted: the robots not expected),
     send the world the batch of commands, and route inbox(t+1) while the
     world steps physics.
A broadcast is accepted only on the sender's own key with a matching id.
Malformed, stale, repeated and unexpected messages are dropped and counted.
"""
from __future__ import annotations

import sys
import threading
import time

import numpy as np

from subcdm.core import protocol as P
from subcdm.core.node_control import Control, Counters
from subcdm.core.node_main import node_parser, parse_conf, serve, undeclare_all
from subcdm.core.run_plan import RunPlan
from subcdm.core.faults import is_down
from subcdm.core.zenoh_session import blocking_publisher
from subcdm.world.rangegate import RangeGate


class Membership:
    """Which robots a tick expects: not down (the world's frame of the tick
    says who is), and not gone (liveliness lost while not down, e.g.
    kill -9). A robot
    returning from a scheduled absence (a respawn) is waited for, up to the
    deadline, until its liveliness token (declared after its subscribers)
    is back (and, for a respawn, the crashed process's token seen to go);
    the lock is the node's condition variable.

    The one authority on "is a robot lost" (issue 26): every robot the gate
    stops expecting out of the fault schedule is a record in ``reports``
    (id, tick, reason; ``returning``: it missed a scheduled return, so the
    run no longer follows its plan), which the gate sends the orchestrator
    (status ``lost``); a robot reported so whose token comes back is expected
    again and recorded in ``back`` (id, tick, time: the final status's, which
    says who rejoined); the orchestrator keeps no rule of its own."""

    def __init__(self, n: int, cond: threading.Condition, schedule=None, crashes=()):
        self.n, self.cond = n, cond
        self.schedule = schedule or {}     # robot -> [(from, to)] (core/faults.py)
        # robot -> the ticks of its crashes that a respawn follows
        self.respawned = {}
        for rid, at, back in crashes:
            if back is not None:
                self.respawned.setdefault(rid, []).append(at)
        self.left_at = {}         # robot -> the tick of the last liveliness DELETE seen
        self.down = frozenset()   # the robots down at self.tick
        self.alive = set()
        self.gone = set()
        self.lost = []            # every robot seen leave (liveliness), for the final status
        self.reports = []         # robots no longer expected out of the schedule, to send
        self.reported = set()     # of those, the ones not seen back since
        self.back = []            # every return of a reported robot, for the final status
        # robots a return tick is waiting for now (expected()), and of those the
        # ones whose new life's token came and went during the wait: their loss
        # is the return's, said once with what happened (not a second report)
        self.awaiting = set()
        self.died_returning = {}  # robot -> the tick its returning life's token went
        self.tick = 0

    def _report(self, item: dict):
        self.reports.append(item)
        self.reported.add(item["id"])

    def _scheduled_down(self, rid: int, ticks) -> bool:
        return any(is_down(self.schedule, rid, t) for t in ticks)

    def on_alive(self, sample):
        try:
            rid = int(str(sample.key_expr).rsplit("/", 1)[1])
        except ValueError:
            return
        if not 0 <= rid < self.n:
            return              # not a robot of this run: neither alive nor lost
        with self.cond:
            if sample.kind == sample.kind.DELETE:
                self.alive.discard(rid)
                self.left_at[rid] = int(self.tick)
                self.lost.append({"id": rid, "tick": int(self.tick), "time": time.time()})
                if rid not in self.down:
                    self.gone.add(rid)
                # down by the schedule at this tick or the next (a crash's
                # SIGKILL may land while this tick is still being prepared): no
                # loss; a return tick waiting for it: the return's loss (expected);
                # already reported and not back: a stale token, no second loss
                if rid in self.awaiting:
                    self.died_returning[rid] = int(self.tick)
                elif rid in self.reported:
                    pass
                elif not self._scheduled_down(rid, (int(self.tick), int(self.tick) + 1)):
                    self._report({"id": rid, "tick": int(self.tick), "returning": False,
                                  "reason": "its Zenoh link ended out of the fault schedule"})
            else:
                self.alive.add(rid)
                self.gone.discard(rid)
                if rid in self.reported:
                    self.reported.discard(rid)
                    self.back.append({"id": rid, "tick": int(self.tick), "time": time.time()})
            self.cond.notify_all()

    def expected(self, tick: int, down, deadline_s: float, stop) -> frozenset:
        """``down``: the robots down at ``tick`` (its frame's). Call with the lock held."""
        self.tick, self.down = tick, frozenset(down)
        want = [r for r in range(self.n) if r not in self.gone and r not in self.down]
        self.awaiting = {r for r in want if tick > 0 and self._scheduled_down(r, (tick - 1,))}
        self.died_returning = {}
        end = time.monotonic() + deadline_s
        try:
            while not stop() and not all(self._ready(r, tick) for r in want):
                left = end - time.monotonic()
                if left <= 0:
                    break
                self.cond.wait(left)
        finally:
            self.awaiting = set()
        if stop():
            return frozenset(r for r in want if self._ready(r, tick))
        for r in want:
            if not self._ready(r, tick):
                self.gone.add(r)
                returning = tick > 0 and self._scheduled_down(r, (tick - 1,))
                if r in self.died_returning:
                    why = (f"its new process reached the router, then its link ended "
                           f"(liveliness) before it was back, at tick {self.died_returning[r]}")
                elif r in self.alive:
                    why = (f"its crashed process (SIGKILL at tick {self._crash_of(r, tick) - 1}) "
                           f"was never seen leave (liveliness): its respawn cannot be told "
                           f"from it")
                else:
                    why = "no liveliness token: its process never reached the router"
                self._report({
                    "id": r, "tick": tick, "returning": returning,
                    "reason": (f"not back within {deadline_s:g} s of its scheduled return at "
                               f"tick {tick} ({why})") if returning else
                              f"no liveliness token at tick {tick} within the {deadline_s:g} s "
                              f"deadline"})
        return frozenset(r for r in want if self._ready(r, tick))

    def _crash_of(self, rid: int, tick: int):
        """The tick of robot ``rid``'s last crash at or before ``tick`` that a
        respawn follows, or None."""
        return max((c for c in self.respawned.get(rid, ()) if c <= tick), default=None)

    def _ready(self, rid: int, tick: int) -> bool:
        """Alive, and if it was crashed and respawned, seen leave since that
        crash: until the killed process's token is gone (the orchestrator's
        SIGKILL at the tick before the crash may come late, and the router
        then holds one token for both lives) the token is the old life's."""
        if rid not in self.alive:
            return False
        crash = self._crash_of(rid, tick)
        return crash is None or self.left_at.get(rid, -2) >= crash - 1

    def missed_faults(self, tick: int, waited_s: float):
        """The orchestrator did not confirm, within ``waited_s``, the faults
        due before return tick ``tick`` (ctl faults): every robot returning
        there is no longer expected, and the run no longer follows its plan."""
        for r in range(self.n):
            if (r not in self.gone and self._scheduled_down(r, (tick - 1,))
                    and not self._scheduled_down(r, (tick,))):
                self.gone.add(r)
                self._report({
                    "id": r, "tick": tick, "returning": True,
                    "reason": f"not back at its scheduled return at tick {tick}: the "
                              f"orchestrator had not delivered the faults due before it "
                              f"within {waited_s:g} s"})

    def take_reports(self) -> list:
        with self.cond:
            reports, self.reports = self.reports, []
        return reports


class GateNode:
    def __init__(self, session, run: str, config_msg: dict, hosts_router: bool = False):
        self.session, self.run = session, run
        self.hosts_router = hosts_router
        self.plan = RunPlan.of_message(config_msg)
        self.cfg = self.plan.cfg
        self.n = self.cfg.robots
        self.ids = list(range(self.n))
        self.gate = RangeGate.of_plan(self.plan)
        self.counters = Counters()
        self.cond = threading.Condition()
        self.control = Control(run, self.counters, self.cond)
        self.members = Membership(self.n, self.cond, self.plan.down, self.plan.crashes)
        self.returns = self.plan.return_ticks
        self.frames = {}          # tick -> frame message (the world sends one per tick)
        self.tick = -1            # the tick whose outputs are collected
        self.expected = frozenset()
        self.outs = {}            # robot -> (wheels, telemetry, broadcast) of self.tick
        self.in_pubs = [blocking_publisher(session, P.robot_key(run, r, "in"))
                        for r in range(self.n)]
        self.commands_pub = blocking_publisher(session, P.key(run, "gate/commands"))
        self.status_pub = blocking_publisher(session, P.key(run, "gate/status"))
        self.handles = [
            session.declare_subscriber(P.robot_key(run, "*", "out"), self.on_out),
            session.declare_subscriber(P.key(run, "world/frame"), self.on_frame),
            session.declare_subscriber(P.key(run, "ctl"), self.control.on_ctl),
            session.liveliness().declare_subscriber(P.alive_key(run, "agent", "*"),
                                                    self.members.on_alive, history=True),
            session.liveliness().declare_token(P.alive_key(run, "gate")),
        ]

    # -- callbacks (Zenoh's receiving thread) ----------------------------
    def on_frame(self, sample):
        msg = P.receive(sample, "frame", self.run, self.counters.drop,
                        lambda m: P.check_frame(m, self.n))
        if msg is None:
            return
        with self.cond:
            tick = msg["tick"]
            if tick <= self.tick or tick in self.frames:
                self.counters.drop("stale")
            elif tick >= self.cfg.max_ticks or tick > self.tick + 1:
                self.counters.drop("future")      # the world sends tick t+1 after t
            else:
                self.frames[tick] = msg
                self.cond.notify_all()

    def on_out(self, sample):
        got = P.receive(sample, "out", self.run, self.counters.drop,
                        lambda m: (m, *P.check_out_on(m, sample.key_expr)))
        if got is None:
            return
        msg, rid, out = got
        with self.cond:
            tick = msg["tick"]
            if tick != self.tick:
                self.counters.drop("stale" if tick < self.tick else "future")
            elif rid in self.outs or rid not in self.expected:
                self.counters.drop("unexpected")
            else:
                self.outs[rid] = out
                if len(self.outs) == len(self.expected):
                    self.cond.notify_all()

    # -- the loop --------------------------------------------------------
    def _stopped(self, stop, tick) -> bool:
        return self.control.stopped(stop, tick)

    def _all_in(self) -> bool:
        """Every expected robot answered or is gone (call with the lock)."""
        alive = self.members.alive
        return all(r in self.outs or r not in alive for r in self.expected)

    def loop(self, stop: threading.Event):
        cfg = self.cfg
        realtime = cfg.emulator.clock == "realtime"
        period = 1.0 / (cfg.tick_rate * cfg.emulator.speed)
        deadline_s = period if realtime else cfg.emulator.deadline_s
        stall = self.plan.stall_s
        self.status_pub.put(P.encode("status", self.run, 0, kind="gate", status="ready"))
        while not self.control.started.is_set() and not stop.is_set():
            self.control.started.wait(0.1)
        t0 = time.monotonic()
        inboxes = {}
        tick = 0
        while tick < cfg.max_ticks:
            with self.cond:
                end = time.monotonic() + stall
                while (tick not in self.frames and not self._stopped(stop, tick)
                       and time.monotonic() < end):
                    self.cond.wait(0.5)
                frame = self.frames.pop(tick, None)
                if frame is None:
                    break      # stopped, or the world is gone
                if tick in self.returns and not self._faults_delivered(stop, tick, stall):
                    if self._stopped(stop, tick):
                        break
                    self.members.missed_faults(tick, stall)
                expected = self.members.expected(tick, frame["down"], deadline_s,
                                                 lambda: self._stopped(stop, tick))
                self.tick, self.expected, self.outs = tick, expected, {}
            self._send_reports()
            if realtime:       # the tick's slot starts on the wall clock
                delay = t0 + tick * period - time.monotonic()
                if delay > 0:
                    stop.wait(delay)
            self._send_inputs(tick, frame, expected, inboxes)
            end = (t0 + (tick + 1) * period) if realtime else time.monotonic() + deadline_s
            with self.cond:
                while not self._all_in() and not self._stopped(stop, tick):
                    left = end - time.monotonic()
                    if left <= 0:
                        break
                    self.cond.wait(left)
                if not self._all_in() and self._stopped(stop, tick):
                    break    # stopped mid-tick: nobody reads this tick; its robots are not late
                outs = self.outs
                self.tick = tick + 0.5      # outputs of this tick arriving now are stale
            late = sorted(r for r in expected if r not in outs)
            self.counters.late += len(late)
            self._send_commands(tick, outs, late)
            poses = np.array(frame["poses"], dtype=np.float64).reshape(self.n, 3)
            tx = {r: o[2] for r, o in outs.items() if o[2] is not None}
            self.gate.send(tick, poses, tx, frozenset(self.ids) - expected)
            inboxes = self.gate.deliver(tick + 1)     # while the world steps physics
            tick += 1
        self._send_reports()
        self.status_pub.put(P.encode("status", self.run, tick, kind="gate", status="finished",
                                     dropped=self.counters.dropped, late=self.counters.late,
                                     lost=self.members.lost, back=self.members.back))
        if self.hosts_router:
            # the run's router lives in this process: the orchestrator and the
            # robots still talk through it (ctl stop, the robots' reports)
            # until the orchestrator ends the run's processes (SIGTERM)
            stop.wait()

    def _faults_delivered(self, stop, tick: int, wait_s: float) -> bool:
        """Wait (lock held) until the orchestrator has delivered every fault due
        before ``tick`` (ctl faults, tick - 1). It times its signals by the
        world states it observes, which may trail this loop by many ticks
        (measured: 50-90 ticks, with 2,000 idle connections on the router): a
        robot's SIGKILL, respawn or SIGCONT landing after its return tick
        would change the run."""
        end = time.monotonic() + wait_s
        while self.control.faults_done < tick - 1 and not self._stopped(stop, tick):
            left = end - time.monotonic()
            if left <= 0:
                return False
            self.cond.wait(min(left, 0.5))
        return self.control.faults_done >= tick - 1

    def _send_reports(self):
        """The robots no longer expected, to the orchestrator (from this
        thread: a Zenoh callback that holds the lock does not publish)."""
        for item in self.members.take_reports():
            self.status_pub.put(P.encode("status", self.run, item["tick"], kind="gate",
                                         status="lost", id=item["id"], reason=item["reason"],
                                         returning=item["returning"]))

    def _send_inputs(self, tick, frame, expected, inboxes):
        g, near = frame["g"], dict((k, row) for k, row in frame["p"])
        get = inboxes.get
        for rid in sorted(expected):
            self.in_pubs[rid].put(P.encode("in", self.run, tick, g=g[rid], p=near.get(rid, []),
                                           m=[list(m) for m in get(rid, ())]))

    def _send_commands(self, tick, outs, late):
        w, tel = [None] * self.n, [None] * self.n
        for rid, (wheels, telemetry, _) in outs.items():
            w[rid], tel[rid] = list(wheels), telemetry
        self.commands_pub.put(P.encode("commands", self.run, tick, w=w, tel=tel, late=late))

    def wake(self):
        """A stop: the loop's waits on the condition end now (core/node_main.py)."""
        with self.cond:
            self.cond.notify_all()

    def close(self):
        undeclare_all(*self.handles)


def main(argv=None) -> int:
    conf = parse_conf(node_parser("python -m subcdm.world.gate_node", __doc__), argv)
    return serve(conf, "gate", lambda s, c, msg: GateNode(s, c.run, msg,
                                                          hosts_router=c.mode == "router"))


if __name__ == "__main__":
    sys.exit(main())
