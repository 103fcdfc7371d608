"""The world process: pymunk physics, tiles and sensors behind Zenoh.

Tick t: publish poses(t) and every active robot's sense(t); collect cmd(t)
from every active robot (lock-step: wait up to the deadline; real-time: until
the tick's wall-clock slot ends); a robot that is late stands still and is
counted; publish state(t) (poses and telemetry) and step physics.
Active robots are those alive (liveliness) and not down by the fault
schedule. Malformed, stale and spoofed messages are dropped and counted.
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

from core import protocol as P
from core.params import ROLE_DOWN
from core.faults import is_down
from core.initial import initial_opinions
from core.zenoh_session import add_zenoh_flags, blocking_publisher, fetch_config, open_session


class Counters:
    def __init__(self):
        self.dropped = {}
        self.late = 0

    def drop(self, why: str):
        self.dropped[why] = self.dropped.get(why, 0) + 1


class Membership:
    """Which robots a tick expects: not down by the fault schedule, and not
    gone (liveliness lost while not scheduled down, e.g. kill -9). A robot
    returning from a scheduled absence (a respawn) is waited for, up to the
    deadline, until its liveliness token (declared after its subscribers)
    is back; the lock is the node's condition variable."""

    def __init__(self, n: int, schedule: dict, cond: threading.Condition):
        self.n, self.schedule, self.cond = n, schedule, cond
        self.alive = set()
        self.gone = set()
        self.lost = []
        self.tick = 0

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
                self.lost.append({"id": rid, "tick": int(self.tick), "time": time.time()})
                if not is_down(self.schedule, rid, int(self.tick)):
                    self.gone.add(rid)
            else:
                self.alive.add(rid)
                self.gone.discard(rid)
            self.cond.notify_all()

    def expected(self, tick: int, deadline_s: float, stop) -> frozenset:
        """Call with the lock held."""
        self.tick = tick
        want = [r for r in range(self.n)
                if r not in self.gone and not is_down(self.schedule, r, tick)]
        end = time.monotonic() + deadline_s
        while not stop.is_set() and any(r not in self.alive for r in want):
            left = end - time.monotonic()
            if left <= 0:
                break
            self.cond.wait(left)
        for r in want:
            if r not in self.alive:
                self.gone.add(r)
        return frozenset(r for r in want if r in self.alive)


def schedule_of(config_msg):
    """robot id -> list of (from_tick, to_tick) down intervals (faults)."""
    return {int(k): [tuple(iv) for iv in v]
            for k, v in (config_msg.get("down_schedule") or {}).items()}


class WorldNode:
    def __init__(self, session, run: str, config_msg: dict):
        from core.config import from_dict   # config dataclasses only
        from world.world import World
        self.session, self.run = session, run
        self.cfg = cfg = from_dict(config_msg["config"])
        self.world = World.of_run(cfg)
        self.n = cfg.robots
        self.schedule = schedule_of(config_msg)
        self.counters = Counters()
        self.cond = threading.Condition()
        self.tick = -1
        self.cmds = {}
        self.expected = frozenset()
        self.members = Membership(self.n, self.schedule, self.cond)
        self.alive = self.members.alive
        self.lost = self.members.lost    # robots whose liveliness token went away
        self.stop_tick = None
        self.started = threading.Event()
        self.last_tel = [[op, ROLE_DOWN, 0, None, None]
                         for op in initial_opinions(cfg.seed, cfg.robots)]
        self.sense_pubs = [blocking_publisher(session, P.robot_key(run, r, "sense"))
                           for r in range(self.n)]
        self.poses_pub = blocking_publisher(session, P.key(run, "world/poses"))
        self.state_pub = blocking_publisher(session, P.key(run, "world/state"))
        self.status_pub = blocking_publisher(session, P.key(run, "world/status"))
        self.subs = [
            session.declare_subscriber(P.robot_key(run, "*", "cmd"), self.on_cmd),
            session.declare_subscriber(P.key(run, "ctl"), self.on_ctl),
            session.liveliness().declare_subscriber(P.alive_key(run, "agent", "*"),
                                                    self.members.on_alive, history=True),
        ]
        self.token = session.liveliness().declare_token(P.alive_key(run, "world"))

    # -- callbacks -------------------------------------------------------
    def on_cmd(self, sample):
        try:
            rid = P.robot_id_of(sample.key_expr)
            msg = P.decode(sample.payload.to_bytes(), "cmd", self.run)
            wheels = P.check_cmd(msg, rid)
        except P.ProtocolError:
            self.counters.drop("malformed")
            return
        with self.cond:
            if msg["tick"] != self.tick:
                self.counters.drop("stale" if msg["tick"] < self.tick else "future")
                return
            if rid in self.cmds or rid not in self.expected:
                self.counters.drop("unexpected")
                return
            self.cmds[rid] = (wheels, msg["tel"])
            if self._all_in():
                self.cond.notify_all()

    def on_ctl(self, sample):
        try:
            msg = P.decode(sample.payload.to_bytes(), "ctl", self.run)
        except P.ProtocolError:
            self.counters.drop("malformed")
            return
        with self.cond:
            if msg["op"] == "start":
                self.started.set()
            elif msg["op"] == "stop":
                self.stop_tick = msg["tick"]
                self.started.set()
            self.cond.notify_all()

    def _all_in(self) -> bool:
        """Every expected robot has answered or is gone (call with the lock)."""
        return all(r in self.cmds or r not in self.alive for r in self.expected)

    # -- the loop --------------------------------------------------------
    def status(self, status: str, **extra):
        self.status_pub.put(P.encode("status", self.run, max(int(self.tick), 0), kind="world",
                                     status=status, **extra))

    def run_loop(self, stop: threading.Event):
        cfg = self.cfg
        realtime = cfg.emulator.clock == "realtime"
        period = 1.0 / (cfg.tick_rate * cfg.emulator.speed)
        deadline_s = period if realtime else cfg.emulator.deadline_s
        self.expected = frozenset()
        self.status("ready")
        while not self.started.is_set() and not stop.is_set():
            self.started.wait(0.1)
        t0 = time.monotonic()
        for tick in range(cfg.max_ticks):
            if stop.is_set() or (self.stop_tick is not None and tick >= self.stop_tick):
                break
            for rid in range(self.n):
                self.world.set_down(rid, is_down(self.schedule, rid, tick))
            poses = self.world.poses()
            senses = self.world.sense(tick)
            flat = poses.ravel().tolist()
            with self.cond:
                self.tick = tick
                self.cmds = {}
                self.expected = self.members.expected(tick, deadline_s, stop)
                expected = self.expected
            self.poses_pub.put(P.encode("poses", self.run, tick, poses=flat,
                                        active=sorted(expected)))
            for rid in sorted(expected):
                s = senses[rid]
                self.sense_pubs[rid].put(P.encode("sense", self.run, tick, g=s.ground, p=s.proximity))
            end = (t0 + (tick + 1) * period) if realtime else time.monotonic() + deadline_s
            with self.cond:
                while (not self._all_in() and not stop.is_set()
                       and (self.stop_tick is None or tick < self.stop_tick)):
                    left = end - time.monotonic()
                    if left <= 0:
                        break
                    self.cond.wait(left)
                if not self._all_in() and (stop.is_set() or (
                        self.stop_tick is not None and tick >= self.stop_tick)):
                    break    # stopped mid-tick: nobody reads this tick; its robots are not late
                cmds = self.cmds
                self.tick = tick + 0.5      # late cmds of this tick are now stale
                late = sorted(r for r in expected if r not in cmds)
                self.counters.late += len(late)
            wheels = [None] * self.n
            tel = []
            for rid in range(self.n):
                got = cmds.get(rid)
                if got is not None:
                    wheels[rid] = got[0]
                    self.last_tel[rid] = got[1]
                    tel.append(got[1])
                else:
                    last = self.last_tel[rid]
                    tel.append([last[0], ROLE_DOWN, 0, None, None])
            self.state_pub.put(P.encode("state", self.run, tick, poses=flat, tel=tel, late=late))
            self.world.step(wheels)
            if realtime:
                delay = t0 + (tick + 1) * period - time.monotonic()
                if delay > 0:
                    stop.wait(delay)
        self.status("finished", dropped=self.counters.dropped, late=self.counters.late,
                    lost=self.lost)

    def close(self):
        try:
            self.token.undeclare()
            for s in self.subs:
                s.undeclare()
        except Exception:
            pass


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m world", description=__doc__)
    add_zenoh_flags(ap)
    ap.add_argument("--run", required=True)
    ap.add_argument("--lease-ms", type=int, default=1000)
    args = ap.parse_args(argv)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    session = open_session(args, lease_ms=args.lease_ms, user="world")
    try:
        msg = P.decode(fetch_config(session, P.key(args.run, "config")), "config", args.run)
        node = WorldNode(session, args.run, msg)
        node.run_loop(stop)
        time.sleep(0.2)   # let the last messages leave before the session closes
        node.close()
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
