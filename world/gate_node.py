"""The range-gate service: the 1 m radio medium between robot processes.

For tick t it takes the world's poses(t) and every active robot's tx(t)
(a broadcast is accepted only on the sender's own key with a matching id),
routes them with ``world.rangegate.route`` (drops, period, mute) and
publishes inbox(t+1) to every robot active at t+1. inbox(0) is empty.
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

import numpy as np

from core import protocol as P
from core.seeding import derive_seed
from core.zenoh_session import add_zenoh_flags, blocking_publisher, fetch_config, open_session
from world.node import Counters, Membership, schedule_of
from world.rangegate import route


class GateNode:
    def __init__(self, session, run: str, config_msg: dict):
        from core.config import from_dict
        self.session, self.run = session, run
        self.cfg = cfg = from_dict(config_msg["config"])
        self.n = cfg.robots
        self.ids = list(range(self.n))
        self.schedule = schedule_of(config_msg)
        self.rng = np.random.default_rng(derive_seed(cfg.seed, "radio"))
        self.counters = Counters()
        self.cond = threading.Condition()
        self.poses = {}          # tick -> (np poses, active frozenset)
        self.tx = {}             # tick -> {id: payload or None}
        self.members = Membership(self.n, self.schedule, self.cond)
        self.alive = self.members.alive
        self.lost = self.members.lost
        self.stopped = False
        self.inbox_pubs = [blocking_publisher(session, P.robot_key(run, r, "inbox"))
                           for r in range(self.n)]
        self.status_pub = blocking_publisher(session, P.key(run, "gate/status"))
        self.subs = [
            session.declare_subscriber(P.robot_key(run, "*", "tx"), self.on_tx),
            session.declare_subscriber(P.key(run, "world/poses"), self.on_poses),
            session.declare_subscriber(P.key(run, "ctl"), self.on_ctl),
            session.liveliness().declare_subscriber(P.alive_key(run, "agent", "*"),
                                                    self.members.on_alive, history=True),
        ]
        self.token = session.liveliness().declare_token(P.alive_key(run, "gate"))
        self.next_tick = 0

    def on_poses(self, sample):
        try:
            msg = P.decode(sample.payload.to_bytes(), "poses", self.run)
            P.check_poses(msg, self.n)
            poses = np.array(msg["poses"], dtype=np.float64).reshape(self.n, 3)
            active = frozenset(msg["active"])
        except (P.ProtocolError, ValueError, TypeError):
            self.counters.drop("malformed")
            return
        with self.cond:
            if msg["tick"] < self.next_tick:
                self.counters.drop("stale")
                return
            if msg["tick"] >= self.cfg.max_ticks:
                self.counters.drop("future")      # beyond the run
                return
            self.poses[msg["tick"]] = (poses, active)
            self.cond.notify_all()

    def on_tx(self, sample):
        try:
            rid = P.robot_id_of(sample.key_expr)
            msg = P.decode(sample.payload.to_bytes(), "tx", self.run)
            payload = P.check_tx(msg, rid)
        except P.ProtocolError:
            self.counters.drop("malformed")
            return
        with self.cond:
            tick = msg["tick"]
            if tick < self.next_tick:
                self.counters.drop("stale")
                return
            if tick > self.next_tick:
                # a robot sends tx(t) only after its inbox(t), which the gate
                # publishes once next_tick == t: a later tick is garbage
                self.counters.drop("future")
                return
            box = self.tx.setdefault(tick, {})
            if rid in box or not 0 <= rid < self.n:
                self.counters.drop("unexpected")
                return
            box[rid] = payload
            self.cond.notify_all()

    def on_ctl(self, sample):
        try:
            msg = P.decode(sample.payload.to_bytes(), "ctl", self.run)
        except P.ProtocolError:
            self.counters.drop("malformed")
            return
        if msg["op"] == "stop":
            with self.cond:
                self.stopped = True
                self.cond.notify_all()

    def publish_inboxes(self, tick, inboxes, receivers):
        for rid in sorted(receivers):
            items = inboxes.get(rid, ())
            self.inbox_pubs[rid].put(P.encode("inbox", self.run, tick, m=[list(m) for m in items]))

    def run_loop(self, stop: threading.Event):
        cfg = self.cfg
        realtime = cfg.emulator.clock == "realtime"
        deadline_s = 1.0 / (cfg.tick_rate * cfg.emulator.speed) if realtime else cfg.emulator.deadline_s
        self.status_pub.put(P.encode("status", self.run, 0, kind="gate", status="ready"))
        tick = 0
        while not stop.is_set():
            with self.cond:
                while tick not in self.poses and not stop.is_set() and not self.stopped:
                    self.cond.wait(0.2)
                if stop.is_set() or self.stopped:
                    break
                poses, active = self.poses.pop(tick)
            if tick == 0:
                self.publish_inboxes(0, {}, active)
            end = time.monotonic() + deadline_s
            with self.cond:
                while not stop.is_set() and not self.stopped:
                    box = self.tx.get(tick, {})
                    if all(r in box or r not in self.alive for r in active):
                        break
                    left = end - time.monotonic()
                    if left <= 0:
                        self.counters.late += sum(1 for r in active if r not in box)
                        break
                    self.cond.wait(left)
                if stop.is_set() or self.stopped:
                    # the run is over: inbox(tick+1) is for a tick nobody runs,
                    # and a tx(tick) still on its way is not stale
                    break
                box = self.tx.pop(tick, {})
                self.next_tick = tick + 1
                for t in [t for t in self.tx if t < tick]:
                    del self.tx[t]
                receivers = self.members.expected(tick + 1, deadline_s, stop)
            muted = frozenset(self.ids) - active
            outboxes = {r: box.get(r) for r in active}
            inboxes = route(tick, self.ids, poses, outboxes, cfg.comm, self.rng, muted)
            self.publish_inboxes(tick + 1, inboxes, receivers)
            tick += 1
        self.status_pub.put(P.encode("status", self.run, tick, kind="gate", status="finished",
                                     dropped=self.counters.dropped, late=self.counters.late,
                                     lost=self.lost))

    def close(self):
        try:
            self.token.undeclare()
            for s in self.subs:
                s.undeclare()
        except Exception:
            pass


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m world.gate_node", description=__doc__)
    add_zenoh_flags(ap)
    ap.add_argument("--run", required=True)
    ap.add_argument("--lease-ms", type=int, default=1000)
    args = ap.parse_args(argv)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    session = open_session(args, lease_ms=args.lease_ms, user="gate")
    try:
        msg = P.decode(fetch_config(session, P.key(args.run, "config")), "config", args.run)
        node = GateNode(session, args.run, msg)
        node.run_loop(stop)
        time.sleep(0.2)
        node.close()
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
